/* The derivatives at the end of CVODE's last step, read from its Nordsieck
 * array. record_step takes every derivative 0..q there after every step;
 * CVodeGetDky gives one a call, each with its argument checks, a linear
 * combination of q - k + 1 vectors and a rescaling, and on small models
 * those calls were 15 % of a run's instructions (reflex_stiff, He single).
 *
 * The array is CVODE's private state: this file alone includes
 * cvode_impl.h, from the SUNDIALS source that tools/build_sundials.sh built
 * the libraries with (installed as include/nm-private), so the layout is
 * the libraries' own. */
#include "cvode_impl.h"

#include <math.h>

#include "nm_internal.h"

int nm__cvode_dky_at_end(void *cvode_mem, double t, int q, N_Vector *dky)
{
    CVodeMem cv = (CVodeMem)cvode_mem;
    if (cv == NULL || t != cv->cv_tn || !(cv->cv_h > 0.0) || q < 0 || q > cv->cv_q)
        return 0;
    const sunindextype n = N_VGetLength(dky[0]);
    const int qc = cv->cv_q;
    const double *zn[L_MAX];
    for (int j = 0; j <= qc; j++)
        zn[j] = N_VGetArrayPointer(cv->cv_zn[j]);
    /* CVodeGetDky sums c_j zn[j] over j = q..k, c_j = j! / (j - k)! s^(j - k),
     * then scales by h^-k. At the step's end s = (t - tn) / h is +0 (h > 0),
     * so every term past k is a signed zero, the sign of its zn[j], and the
     * sum is k! zn[k] to the bit, but for its sign where that is zero: -0
     * only if every term is. Terms that are not finite (0 x inf) do not
     * occur: CVODE accepts no step with them. */
    /* k! (exact in any order for k <= 5) and h^k, as CVODE's loops multiply it */
    double ck = 1.0, hk = 1.0;
    for (int k = 0; k <= q; k++) {
        if (k > 0) {
            ck *= k;
            hk *= cv->cv_h;
        }
        const double r = k > 0 ? 1.0 / hk : 1.0; /* SUNRpowerI(h, -k) */
        const double *restrict x = zn[k];
        double *restrict z = N_VGetArrayPointer(dky[k]);
        for (sunindextype i = 0; i < n; i++) {
            double v = ck * x[i];
            if (v == 0.0) {
                int negative = 1;
                for (int j = k; j <= qc && negative; j++)
                    negative = signbit(zn[j][i]) != 0;
                v = negative ? -0.0 : 0.0;
            }
            z[i] = r * v;
        }
    }
    return 1;
}
