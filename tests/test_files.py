"""The JSON row writer (l1sym.io.files.write_rows_json): read back by the standard library's parser, every
finite double is the same double and every non-finite one is null, in any layout and across block ends."""

from __future__ import annotations

import io
import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from l1sym.io import files
from l1sym.io.files import write_rows_json


def _read_back(arr) -> np.ndarray:
    fh = io.StringIO()
    write_rows_json(fh, arr)
    return np.array(json.loads(fh.getvalue()), dtype=float)  # null -> nan


def _expected(arr) -> np.ndarray:
    out = np.array(arr, dtype=float)
    out[~np.isfinite(out)] = np.nan
    return out


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(0, 40), st.integers(1, 4)),
        elements=st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
    )
)
def test_rows_read_back_exactly(arr):
    back = _read_back(arr).reshape(arr.shape)
    np.testing.assert_array_equal(back, _expected(arr))  # NaN == NaN for assert_array_equal
    signs = np.signbit(back[np.isfinite(back)]) == np.signbit(arr[np.isfinite(arr)])
    assert signs.all()  # -0.0 stays -0.0


def test_blocks_and_views(monkeypatch):
    monkeypatch.setattr(files, "_BLOCK", 7)  # many block ends
    rng = np.random.default_rng(1)
    base = rng.standard_normal((50, 6)) * 10.0 ** rng.integers(-300, 300, (50, 6))
    base[3, 2], base[17, 0], base[49, 5] = np.nan, np.inf, -np.inf
    for view in (base, base[:, 1:4], base[::3, ::-2], base[:, 0]):  # non-contiguous views as the results are
        np.testing.assert_array_equal(_read_back(view), _expected(view))
    assert _read_back(np.zeros((0, 3))).size == 0


def test_write_npz_is_numpys_savez_byte_for_byte(monkeypatch):
    """io.files.write_npz writes the file numpy.savez writes (the members' times fixed): C-ordered arrays and views
    from their own buffers, the rest (Fortran order, objects, structured, strings) through numpy's writer."""
    import time
    import zipfile

    from l1sym.io.files import write_npz

    monkeypatch.setattr(time, "localtime", lambda *a: time.struct_time((2026, 1, 2, 3, 4, 5, 0, 2, 0)))
    rng = np.random.default_rng(0)
    big = rng.normal(size=(3000, 5))
    arrays = {
        "a": big,
        "view": big[:, 1:3],
        "fortran": np.asfortranarray(big),
        "scalar": np.float64(3.5),
        "empty": np.zeros((0, 3)),
        "ints": np.arange(7),
        "flags": np.array([True, False]),
        "complex": rng.normal(size=4) + 1j,
        "text": np.array(["ab", "c"]),
        "objects": np.array([1, "x"], dtype=object),
        "record": np.zeros(3, dtype=[("x", "f8"), ("y", "i4")]),
        "long_shape": np.zeros((1,) * 20),
    }
    ours, theirs = io.BytesIO(), io.BytesIO()
    write_npz(ours, arrays)
    np.savez(theirs, **arrays)
    assert ours.getvalue() == theirs.getvalue()
    assert zipfile.ZipFile(ours).namelist() == [f"{k}.npy" for k in arrays]
