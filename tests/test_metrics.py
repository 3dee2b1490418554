"""Error metrics against direct numpy formulas; chunking does not change the result."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from coddyac_batch.metrics import (
    error_aggregate,
    error_chunk,
    error_combine,
    error_report,
    kg_error,
    max_error,
    mse,
)
from tests.naive.metrics import error_chunk_reference

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def direct(original, decoded) -> dict:
    """The GUIDE.md section 2 formulas, written out on whole float64 arrays."""
    a = np.asarray(original, dtype=np.float64)
    d = np.asarray(decoded, dtype=np.float64)
    e = a.mean(axis=1, keepdims=True)  # each frame's mean vertex, repeated over its vertices
    return {
        "kg": 100 * np.linalg.norm((a - d).ravel()) / np.linalg.norm((a - e).ravel()),
        "mse": float(np.mean((a - d) ** 2)),
        "max_error": float(np.max(np.sqrt(np.sum((a - d) ** 2, axis=2)))),
    }


@st.composite
def animation_pairs(draw):
    frames = draw(st.integers(1, 6))
    vertices = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    scale = draw(st.sampled_from([1e-3, 1.0, 1e3]))
    offset = draw(st.sampled_from([0.0, 1.0, 1e4]))
    noise = draw(st.sampled_from([0.0, 1e-6, 1e-2, 1.0]))
    rng = np.random.default_rng(seed)
    a = (rng.standard_normal((frames, vertices, 3)) * scale + offset).astype(np.float32)
    d = (a + rng.standard_normal(a.shape) * noise * scale).astype(np.float32)
    return a, d


@SETTINGS
@given(animation_pairs())
def test_matches_direct_formula(pair):
    a, d = pair
    # A single vertex (or all vertices of every frame on one point) has a zero denominator,
    # tested on its own below.
    centered = a.astype(np.float64) - a.astype(np.float64).mean(axis=1, keepdims=True)
    assume(np.sum(centered**2) > 0)
    want = direct(a, d)
    got = error_report(a, d)
    assert set(got) == {"kg", "mse", "max_error"}
    assert got["mse"] == pytest.approx(want["mse"], rel=1e-12, abs=0)
    assert got["max_error"] == pytest.approx(want["max_error"], rel=1e-15, abs=0)
    assert got["kg"] == pytest.approx(want["kg"], rel=1e-9, abs=0)
    assert kg_error(a, d) == got["kg"]
    assert mse(a, d) == got["mse"]
    assert max_error(a, d) == got["max_error"]


@SETTINGS
@given(animation_pairs(), st.integers(1, 45))
def test_chunked_equals_unchunked(pair, chunk):
    a, d = pair
    whole = error_report(a, d, block_vertices=a.shape[1])
    chunked = error_report(a, d, block_vertices=chunk)
    # The max is taken over identically computed per-vertex values: exactly equal. Sums are
    # regrouped: equal up to rounding.
    assert chunked["max_error"] == whole["max_error"]
    assert chunked["mse"] == pytest.approx(whole["mse"], rel=1e-12, abs=0)
    if math.isfinite(whole["kg"]):
        assert chunked["kg"] == pytest.approx(whole["kg"], rel=1e-10, abs=0)
    else:
        assert chunked["kg"] == whole["kg"]


@SETTINGS
@given(animation_pairs(), st.data())
def test_chunks_combine_in_any_order(pair, data):
    a, d = pair
    n = a.shape[1]
    assume(n > 1)
    cuts = sorted(set(data.draw(st.lists(st.integers(1, n - 1), max_size=5))))
    bounds = list(zip([0, *cuts], [*cuts, n]))
    order = data.draw(st.permutations(bounds))
    want = error_report(a, d)
    combined = error_aggregate(error_combine(error_chunk(a[:, s:e], d[:, s:e]) for s, e in order))
    assert combined["max_error"] == want["max_error"]
    assert combined["mse"] == pytest.approx(want["mse"], rel=1e-12)
    assert combined["kg"] == pytest.approx(want["kg"], rel=1e-10)


def test_known_values():
    # Two vertices at +-1 on x in one frame: E(A) = 0, ||A - E(A)||^2 = 2.
    a = np.array([[[1.0, 0, 0], [-1.0, 0, 0]]])
    d = np.array([[[1.0, 0.5, 0], [-1.0, 0, 0]]])
    r = error_report(a, d)
    assert r["kg"] == pytest.approx(100 * 0.5 / math.sqrt(2))
    assert r["mse"] == pytest.approx(0.25 / 6)
    assert r["max_error"] == pytest.approx(0.5)


def test_identical_is_zero():
    a = np.random.default_rng(0).standard_normal((3, 10, 3)).astype(np.float32)
    assert error_report(a, a.copy()) == {"kg": 0.0, "mse": 0.0, "max_error": 0.0}


def test_kg_is_translation_invariant_in_the_denominator():
    # The mesh far from the origin: a naive sum(x^2) - sum(x)^2/n would cancel badly.
    rng = np.random.default_rng(1)
    a = rng.standard_normal((4, 500, 3))
    d = a + rng.standard_normal(a.shape) * 1e-3
    near = error_report(a, d, block_vertices=7)
    far = error_report(a + 1e7, d + 1e7, block_vertices=7)
    assert far["kg"] == pytest.approx(near["kg"], rel=1e-6)


@pytest.mark.parametrize(
    "original",
    [
        np.array([[[1.0, 2.0, 3.0]], [[4.0, 5.0, 6.0]]]),  # one vertex, moving
        np.full((3, 4, 3), 0.5),  # every vertex of every frame on the centroid
    ],
)
def test_zero_denominator(original):
    assert error_report(original, original.copy())["kg"] == 0.0
    shifted = original + 0.25
    r = error_report(original, shifted)
    assert r["kg"] == math.inf
    assert r["mse"] == pytest.approx(0.0625)
    assert r["max_error"] == pytest.approx(0.25 * math.sqrt(3))


def test_nan_propagates():
    a = np.zeros((2, 3, 3))
    a[:, 1, 0] = 1.0
    d = a.copy()
    d[1, 2, 1] = np.nan
    r = error_report(a, d, block_vertices=1)
    assert all(math.isnan(r[k]) for k in ("kg", "mse", "max_error"))


def test_inputs_not_modified():
    rng = np.random.default_rng(2)
    a = rng.standard_normal((2, 50, 3))
    d = rng.standard_normal((2, 50, 3))
    a0, d0 = a.copy(), d.copy()
    error_report(a, d, block_vertices=16)
    np.testing.assert_array_equal(a, a0)
    np.testing.assert_array_equal(d, d0)


def test_memmap_and_lists(tmp_path):
    a = np.lib.format.open_memmap(tmp_path / "a.npy", mode="w+", dtype=np.float32,
                                  shape=(2, 9, 3))
    a[:] = np.arange(54).reshape(2, 9, 3)
    d = np.asarray(a) + 1
    assert error_report(a, d, block_vertices=4) == pytest.approx(error_report(np.array(a), d))
    assert error_report(a.tolist(), d.tolist())["mse"] == pytest.approx(1.0)


def test_bad_arguments():
    a = np.zeros((2, 3, 3))
    with pytest.raises(ValueError, match=r"\(2, 4, 3\)"):
        error_report(a, np.zeros((2, 4, 3)))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        error_report(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="no frames"):
        error_report(np.zeros((0, 3, 3)), np.zeros((0, 3, 3)))
    with pytest.raises(ValueError, match="no vertices"):
        error_report(np.zeros((2, 0, 3)), np.zeros((2, 0, 3)))
    with pytest.raises(ValueError, match="block_vertices"):
        error_report(a, a, block_vertices=0)
    with pytest.raises(ValueError, match="frames"):
        error_combine([error_chunk(a, a), error_chunk(np.zeros((3, 3, 3)), np.zeros((3, 3, 3)))])
    with pytest.raises(ValueError, match="at least one"):
        error_combine([])


def test_real_data_set():
    path = DATA / "fox_walk" / "fox_walk.npz"
    if not path.is_file():
        pytest.skip(f"real data absent: {path} (../shared/data is not mounted here)")
    with np.load(path) as z:
        a = z["vertices"]
    rng = np.random.default_rng(0)
    d = (a + rng.standard_normal(a.shape) * 0.01).astype(np.float32)
    got = error_report(a, d, block_vertices=37)
    want = direct(a, d)
    assert got["kg"] == pytest.approx(want["kg"], rel=1e-9)
    assert got["mse"] == pytest.approx(want["mse"], rel=1e-12)
    assert got["max_error"] == pytest.approx(want["max_error"], rel=1e-15)


# ----------------------------------------------------------------------------- kernel vs reference
# error_chunk runs a numba kernel; error_chunk_reference is the numpy formulation it replaced.

KERNEL_DTYPES = [np.float16, np.float32, np.float64, ">f8", "<f4", np.int16, np.int32, np.int64,
                 np.uint8, np.bool_, np.longdouble]


def _layout(x: np.ndarray, how: str) -> np.ndarray:
    if how == "contiguous":
        return x
    if how == "strided":  # every other vertex of a twice as long array
        big = np.repeat(x, 2, axis=1)
        return big[:, ::2]
    if how == "fortran":
        return np.asfortranarray(x)
    if how == "readonly":
        y = x.copy()
        y.setflags(write=False)
        return y
    if how == "reversed":
        return x[::-1, ::-1, ::-1].copy()[::-1, ::-1, ::-1]
    raise AssertionError(how)


@st.composite
def kernel_pairs(draw):
    frames = draw(st.integers(1, 5))
    vertices = draw(st.integers(0, 50))
    seed = draw(st.integers(0, 2**32 - 1))
    scale = draw(st.sampled_from([1e-3, 1.0, 1e3]))
    offset = draw(st.sampled_from([0.0, -1.0, 1e3, 1e7]))
    noise = draw(st.sampled_from([0.0, 1e-6, 1e-2, 1.0]))
    dtypes = [np.dtype(draw(st.sampled_from(KERNEL_DTYPES))) for _ in range(2)]
    layouts = [draw(st.sampled_from(["contiguous", "strided", "fortran", "readonly", "reversed"]))
               for _ in range(2)]
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((frames, vertices, 3)) * scale + offset
    d = a + rng.standard_normal(a.shape) * noise * scale
    out = []
    for x, dt, how in zip((a, d), dtypes, layouts):
        if dt.kind in "iu":
            info = np.iinfo(dt)
            x = np.clip(np.rint(x), info.min, info.max)
        elif dt.kind == "b":
            x = x > offset
        elif dt == np.float16:
            x = np.clip(x, -6e4, 6e4)  # finite in float16
        out.append(_layout(x.astype(dt), how))
    return out[0], out[1]


def _assert_partials_close(got: dict, want: dict, original) -> None:
    assert set(got) == set(want)
    assert got["n"] == want["n"]
    assert got["max_sq"] == want["max_sq"]  # identical per-vertex values: bit-identical max
    assert got["sse"] == pytest.approx(want["sse"], rel=1e-12, abs=0)
    for key in ("shift", "mean", "m2"):
        assert got[key].dtype == np.float64 and got[key].shape == want[key].shape
    np.testing.assert_array_equal(got["shift"], want["shift"])
    if want["n"] == 0:
        np.testing.assert_array_equal(got["mean"], want["mean"])
        np.testing.assert_array_equal(got["m2"], want["m2"])
        return
    rel = np.asarray(original, dtype=np.float64) - want["shift"][:, None, :]
    extent = np.abs(rel).max(axis=1)  # (F, 3): the scale the per-frame rounding is relative to
    # Means relative to the frame's extent (a mean can be ~0 while the vertices spread widely).
    assert np.all(np.abs(got["mean"] - want["mean"]) <= 1e-13 * extent)
    np.testing.assert_allclose(got["m2"], want["m2"], rtol=1e-9,
                               atol=1e-14 * want["n"] * float((extent**2).max()))


@SETTINGS
@given(kernel_pairs())
def test_kernel_matches_reference(pair):
    a, d = pair
    a0, d0 = a.copy(), d.copy()
    got = error_chunk(a, d)
    want = error_chunk_reference(a, d)
    _assert_partials_close(got, want, a)
    np.testing.assert_array_equal(a, a0)  # inputs are read in place, never modified
    np.testing.assert_array_equal(d, d0)


@SETTINGS
@given(animation_pairs(), st.integers(1, 45))
def test_kernel_chunks_combine_like_reference(pair, chunk):
    a, d = pair
    cuts = range(0, a.shape[1], chunk)
    got = error_combine(error_chunk(a[:, s:s + chunk], d[:, s:s + chunk]) for s in cuts)
    want = error_combine(error_chunk_reference(a[:, s:s + chunk], d[:, s:s + chunk]) for s in cuts)
    _assert_partials_close(got, want, a)


def test_kernel_far_from_origin_m2():
    # m2 of a mesh 1e7 away from the origin, against the exact value (integers on a float64 grid).
    rng = np.random.default_rng(5)
    base = rng.integers(-1000, 1000, size=(3, 4096, 3)).astype(np.float64)
    exact = ((base - base.mean(axis=1, keepdims=True)) ** 2).sum(axis=1)
    got = error_chunk(base + 1e7, base + 1e7)
    np.testing.assert_allclose(got["m2"], exact, rtol=1e-13)
    assert got["sse"] == 0.0 and got["max_sq"] == 0.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", ["original", "decoded", "first_vertex"])
def test_kernel_non_finite_like_reference(bad, where):
    rng = np.random.default_rng(3)
    a = rng.standard_normal((3, 6, 3)).astype(np.float32)
    d = a.astype(np.float64) + 1e-3
    if where == "original":
        a[1, 4, 2] = bad
    elif where == "decoded":
        d[2, 1, 0] = bad
    else:
        a[0, 0, 1] = bad
    got = error_chunk(a, d)
    with np.errstate(invalid="ignore"):  # inf - inf in the reference's float64 temporaries
        want = error_chunk_reference(a, d)
    for key in ("sse", "max_sq"):
        assert got[key] == want[key] or (math.isnan(got[key]) and math.isnan(want[key])), key
    for key in ("shift", "mean", "m2"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-12, equal_nan=True)


def test_kernel_empty_and_zarr_like():
    got = error_chunk(np.zeros((4, 0, 3), np.float32), np.zeros((4, 0, 3)))
    assert got["n"] == 0 and got["max_sq"] == -math.inf and got["m2"].shape == (4, 3)

    class ArrayLike:  # .shape and __array__ only, as a zarr array
        def __init__(self, x):
            self._x, self.shape = x, x.shape

        def __array__(self, dtype=None, copy=None):
            return self._x if dtype is None else self._x.astype(dtype)

    a = np.random.default_rng(4).standard_normal((2, 5, 3))
    got, want = error_chunk(ArrayLike(a), ArrayLike(a + 1)), error_chunk_reference(a, a + 1)
    _assert_partials_close(got, want, a)
