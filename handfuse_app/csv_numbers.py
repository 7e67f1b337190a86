"""The rows of a numeric CSV parsed in one compiled pass: numpy's numbers, sooner.

An hour's imu.csv (720k rows, 54 MB) took numpy's ``loadtxt`` a second or more, over half
of fusing the session from its CSV files (`python -m bench fusion`). The parser here reads
plain decimal numbers only, as handfuse and most loggers write them (a sign, digits, a
point, digits, an exponent), and only where the value is exact to compute: an integer
mantissa below 2^53 divided or multiplied by a power of ten up to 10^22 is one correctly
rounded operation, so it gives the double a correctly rounded reader (numpy's) gives.
Anything else (more digits, 'nan', spaces, a blank line, a ragged row) makes it give up,
and the caller reads the file with numpy as before.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from numba import njit  # interchange imports this module only for a long file

# 10^0 .. 10^22, each exact as a double
_POWERS_OF_TEN = np.array([10.0 ** k for k in range(23)])
_MAX_EXACT_MANTISSA = 2 ** 53

_COMMA, _NEWLINE, _RETURN = ord(","), ord("\n"), ord("\r")
_ZERO, _NINE, _POINT, _MINUS, _PLUS = ord("0"), ord("9"), ord("."), ord("-"), ord("+")
_E_LOWER, _E_UPPER = ord("e"), ord("E")


@njit(cache=True, nogil=True)
def _parse(buf, width, empty_as_nan, out, powers):
    """Fill out (rows, width) from the bytes buf; the number of rows, or -1 where the text
    is anything but plain decimal numbers, width to a line, exact to compute."""
    n = buf.size
    i = 0
    row = 0
    while i < n:
        if row >= out.shape[0]:
            return -1
        for col in range(width):
            start = i
            negative = False
            if i < n and (buf[i] == _MINUS or buf[i] == _PLUS):
                negative = buf[i] == _MINUS
                i += 1
            mantissa = 0
            digits = 0
            point_shift = 0  # digits after the point
            seen_point = False
            while i < n:
                c = buf[i]
                if _ZERO <= c <= _NINE:
                    mantissa = mantissa * 10 + (c - _ZERO)
                    digits += 1
                    point_shift += seen_point
                    if mantissa > _MAX_EXACT_MANTISSA:
                        return -1
                elif c == _POINT and not seen_point:
                    seen_point = True
                else:
                    break
                i += 1
            exponent = 0
            if digits > 0 and i < n and (buf[i] == _E_LOWER or buf[i] == _E_UPPER):
                i += 1
                exponent_negative = False
                if i < n and (buf[i] == _MINUS or buf[i] == _PLUS):
                    exponent_negative = buf[i] == _MINUS
                    i += 1
                exponent_digits = 0
                while i < n and _ZERO <= buf[i] <= _NINE:
                    exponent = exponent * 10 + (buf[i] - _ZERO)
                    exponent_digits += 1
                    i += 1
                    if exponent > 400:
                        return -1
                if exponent_digits == 0:
                    return -1
                if exponent_negative:
                    exponent = -exponent
            if digits == 0:
                # an empty cell (what follows is checked below), not a lone sign or point
                if not empty_as_nan or i != start:
                    return -1
                out[row, col] = np.nan
            else:
                shift = point_shift - exponent
                if shift >= 0:
                    if shift > 22:
                        return -1
                    value = mantissa / powers[shift]
                else:
                    if -shift > 22:
                        return -1
                    value = mantissa * powers[-shift]
                out[row, col] = -value if negative else value
            # the cell ends: a comma before the last column, a line's end after it
            if col < width - 1:
                if i >= n or buf[i] != _COMMA:
                    return -1
                i += 1
            else:
                if i < n and buf[i] == _RETURN:
                    i += 1
                if i < n:
                    if buf[i] != _NEWLINE:
                        return -1
                    i += 1
        row += 1
    return row


def parse_rows(text, width: int, *, empty_as_nan: bool = False) -> Optional[np.ndarray]:
    """(rows, width) float64 of the data rows in text (bytes or a memoryview of them, no
    header), the same numbers numpy.loadtxt(delimiter=',') gives; None where the parser
    gives up (the caller then reads them another way). empty_as_nan: an empty cell is NaN,
    not a reason to give up."""
    buf = np.frombuffer(text, dtype=np.uint8)
    if buf.size == 0 or width < 1:
        return None
    out = np.empty((int(np.count_nonzero(buf == _NEWLINE)) + 1, width))
    rows = _parse(buf, width, empty_as_nan, out, _POWERS_OF_TEN)
    return out[:rows] if rows > 0 else None
