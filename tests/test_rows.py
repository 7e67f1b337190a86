"""handfuse_app.rows: the column-at-a-time row tests and norms give numpy's results."""

import numpy as np
import pytest

from handfuse_app import rows


@pytest.mark.parametrize("columns", [1, 2, 3, 7, 9])
def test_row_tests_and_norms_equal_numpys_bit_for_bit(columns):
    rng = np.random.default_rng(columns)
    x = rng.normal(size=(500, columns)) * 10.0 ** rng.uniform(-6, 6, size=(500, columns))
    x[::7, 0] = np.nan
    x[::5, -1] = np.inf
    x[::3] = 0.0
    for view in (x, x[::-1], np.asfortranarray(x), x[::2]):
        assert np.array_equal(rows.all_finite(view), np.all(np.isfinite(view), axis=1))
        assert np.array_equal(rows.any_nonzero(view), np.any(view != 0, axis=1))
        assert np.array_equal(rows.norms(view), np.linalg.norm(view, axis=1), equal_nan=True)
        finite = view[rows.all_finite(view)]
        for part in (finite, finite[1:], view):  # even and odd lengths, and NaN
            assert np.array_equal(rows.column_medians(part), np.median(part, axis=0),
                                  equal_nan=True)


def test_integer_rows_are_normed_as_numpy_does():
    x = np.arange(-12, 12).reshape(8, 3)
    assert np.array_equal(rows.norms(x), np.linalg.norm(x, axis=1))
