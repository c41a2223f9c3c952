/*
 * The .npy sink: NumPy's format 1.0 with one structured record per row, a
 * little-endian double field per signal named as the CSV header names it,
 * so np.load gives data["t"], data["m.rate"], ... in SI. Binary rows cost a
 * fraction of %.17g text. The row count is in the header, so the header is
 * written with room for it and rewritten at the end: the file must be
 * seekable (not a pipe).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "nm/nm.h"

/* Room for the header's shape: "(" then 20 digits. */
#define NPY_SHAPE_DIGITS 20

typedef struct nm_npy {
    FILE *f;
    int n;
    long rows;
    long header_at;
    char *header;           /* the dictionary, shape as %20ld */
    size_t header_len;      /* padded so that data starts at a multiple of 64 */
    double *row;
} nm_npy;

static nm_status npy_write_header(nm_npy *npy)
{
    /* the shape is the one part that changes: print it fixed-width in place */
    char *shape = strstr(npy->header, "'shape': (");
    char digits[NPY_SHAPE_DIGITS + 1];
    snprintf(digits, sizeof digits, "%*ld", NPY_SHAPE_DIGITS, npy->rows);
    memcpy(shape + strlen("'shape': ("), digits, NPY_SHAPE_DIGITS);
    static const unsigned char magic[8] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
    unsigned char len[2] = {(unsigned char)(npy->header_len & 0xff),
                            (unsigned char)(npy->header_len >> 8)};
    if (fseek(npy->f, npy->header_at, SEEK_SET) != 0)
        return NM_ERR_IO;
    fwrite(magic, 1, 8, npy->f);
    fwrite(len, 1, 2, npy->f);
    fwrite(npy->header, 1, npy->header_len, npy->f);
    return ferror(npy->f) ? NM_ERR_IO : NM_OK;
}

static nm_status npy_begin(void *ctx, int n, const char *const *names, const char *const *units)
{
    nm_npy *npy = ctx;
    (void)units; /* SI, as the CSV's units row says */
    if (npy == NULL)
        return NM_ERR_MEMORY;
    npy->n = n;
    npy->header_at = ftell(npy->f);
    if (npy->header_at < 0)
        return NM_ERR_IO; /* not seekable */
    size_t cap = 128 + (size_t)(n + 1) * 16;
    for (int k = 0; k <= n; k++)
        cap += strlen(names[k]) * 2;
    npy->header = malloc(cap + 64);
    npy->row = malloc(((size_t)n + 1) * sizeof *npy->row);
    if (npy->header == NULL || npy->row == NULL)
        return NM_ERR_MEMORY;
    size_t used = (size_t)snprintf(npy->header, cap, "{'descr': [");
    for (int k = 0; k <= n; k++) {
        used += (size_t)snprintf(npy->header + used, cap - used, "%s('", k ? ", " : "");
        for (const char *c = names[k]; *c; c++) /* names are identifiers and dots */
            if (*c != '\'' && *c != '\\')
                npy->header[used++] = *c;
        used += (size_t)snprintf(npy->header + used, cap - used, "', '<f8')");
    }
    used += (size_t)snprintf(npy->header + used, cap - used,
                             "], 'fortran_order': False, 'shape': (%*s,), }", NPY_SHAPE_DIGITS, "0");
    while ((10 + used + 1) % 64 != 0)
        npy->header[used++] = ' ';
    npy->header[used++] = '\n';
    npy->header[used] = '\0';
    npy->header_len = used;
    return npy_write_header(npy);
}

static nm_status npy_row(void *ctx, double t, const double *values)
{
    nm_npy *npy = ctx;
    if (npy == NULL || npy->row == NULL)
        return NM_ERR_MEMORY;
    npy->row[0] = t; /* x86-64 and aarch64 are little-endian, as '<f8' says */
    memcpy(npy->row + 1, values, (size_t)npy->n * sizeof *values);
    if (fwrite(npy->row, sizeof *npy->row, (size_t)npy->n + 1, npy->f) != (size_t)npy->n + 1)
        return NM_ERR_IO;
    npy->rows++;
    return NM_OK;
}

static nm_status npy_end(void *ctx)
{
    nm_npy *npy = ctx;
    if (npy == NULL)
        return NM_ERR_MEMORY;
    nm_status st = NM_OK;
    if (npy->header != NULL) { /* the row count, now known */
        long end = ftell(npy->f);
        st = npy_write_header(npy);
        if (st == NM_OK && fseek(npy->f, end, SEEK_SET) != 0)
            st = NM_ERR_IO;
    }
    if (fflush(npy->f) != 0 || ferror(npy->f))
        st = NM_ERR_IO;
    free(npy->header);
    free(npy->row);
    free(npy);
    return st;
}

nm_sink nm_npy_sink(FILE *f)
{
    nm_sink sink = {NULL, npy_begin, npy_row, npy_end};
    nm_npy *npy = calloc(1, sizeof *npy);
    if (npy != NULL)
        npy->f = f;
    sink.ctx = npy;
    return sink;
}
