/*
 * nm__number_text by Google's double-conversion (Debian's
 * libdouble-conversion-dev, linked statically): its shortest round-trip
 * digits take a few hundred instructions a number, where glibc's %.17g,
 * multi-precision, took ~3,000 (29 % of a He 2001 run's instructions,
 * writing its 2,500 rows).
 */
#include <double-conversion/double-to-string.h>

#include "number_text.h"

namespace {

using double_conversion::DoubleToStringConverter;

/* %g's choices: 1e-4 and 1e16 still in decimal, 1e-5 and 1e17 not; a sign
 * and at least two digits in the exponent; -0 keeps its sign. */
const DoubleToStringConverter converter(DoubleToStringConverter::EMIT_POSITIVE_EXPONENT_SIGN,
                                        "inf", "nan", 'e', -4, 17, 0, 0, 2);

}  // namespace

int nm__number_text(double x, char *buf)
{
    double_conversion::StringBuilder text(buf, NM_NUMBER_TEXT);
    converter.ToShortest(x, &text);
    int n = text.position();
    text.Finalize();
    return n;
}
