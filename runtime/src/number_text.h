/*
 * Decimal text of doubles for the output files: the shortest digits that
 * read back to the same double (0.1, not %.17g's 0.10000000000000001),
 * in %g's layout (exponent below 1e-4 and from 1e17: 1.5e-07, 1e+17),
 * "inf", "-inf" and "nan" as glibc writes them. Shared by C and C++.
 */
#ifndef NM_NUMBER_TEXT_H
#define NM_NUMBER_TEXT_H

#ifdef __cplusplus
extern "C" {
#endif

/* Room for any double's text and its terminating NUL. */
#define NM_NUMBER_TEXT 32

/* Write x into buf (NM_NUMBER_TEXT chars) with a NUL; returns its length. */
int nm__number_text(double x, char *buf);

#ifdef __cplusplus
}
#endif

#endif
