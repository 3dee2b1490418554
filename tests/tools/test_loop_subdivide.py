"""Loop subdivision operator and the chunked trajectory store writer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings

from coddyac_batch.errors import InputError, OutputExistsError
from coddyac_batch.testing import strategies as st
from tools.loop_subdivide import (
    STORE_KEY,
    loop_operator,
    main,
    ping_pong_indices,
    subdivide,
    write_subdivided_store,
)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"

_T = (1 + 5**0.5) / 2
# Vertex positions of st.icosahedron() (outward orientation) and st.octahedron().
ICO_POSITIONS = np.array(
    [(-1, _T, 0), (1, _T, 0), (-1, -_T, 0), (1, -_T, 0), (0, -1, _T), (0, 1, _T),
     (0, -1, -_T), (0, 1, -_T), (_T, 0, -1), (_T, 0, 1), (-_T, 0, -1), (-_T, 0, 1)],
    dtype=np.float64,
)  # fmt: skip
OCTA_POSITIONS = np.array(
    [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], dtype=np.float64
)


# ----------------------------------------------------------------------------- helpers
def n_edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0).shape[0]


def directed_edges(faces):
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def assert_closed_oriented_manifold(faces):
    d = directed_edges(faces)
    uniq, counts = np.unique(d, axis=0, return_counts=True)
    assert counts.max() == 1, "a directed edge appears twice (orientation lost or non-manifold)"
    # Closed: every directed edge has its reverse.
    rev = set(map(tuple, uniq[:, ::-1]))
    assert set(map(tuple, uniq)) == rev


def assert_stochastic(s):
    assert sp.issparse(s) and s.format == "csr" and s.dtype == np.float64
    assert s.has_canonical_format
    assert (s.data >= 0).all()
    np.testing.assert_allclose(np.asarray(s.sum(axis=1)).ravel(), 1.0, rtol=0, atol=1e-12)


def signed_volume(p, faces):
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0


def midpoint_positions(faces, n, p):
    """Positions after st.subdivide (midpoints, same vertex numbering)."""
    e = np.sort(directed_edges(faces), axis=1)
    u = np.unique(e, axis=0)
    return np.vstack([p, (p[u[:, 0]] + p[u[:, 1]]) / 2])


def sphere_mesh(times=2):
    f, n, p = st.icosahedron()[0], 12, ICO_POSITIONS
    for _ in range(times):
        p = midpoint_positions(f, n, p)
        f, n = st.subdivide(f, n)
    return f, n, p / np.linalg.norm(p, axis=1, keepdims=True)


def grid_positions(nx, ny):
    i, j = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="ij")
    return np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], 1).astype(np.float64)


def sort_rows(x):
    return x[np.lexsort(x.T[::-1])]


def write_npz(path, vertices, faces):
    np.savez(path, vertices=np.asarray(vertices, np.float32), faces=np.asarray(faces, np.int32))
    return path


# ----------------------------------------------------------------------------- operator
@pytest.mark.parametrize(
    "mesh",
    [st.octahedron(), st.icosahedron(), st.subdivide(*st.icosahedron(), times=2),
     st.grid_torus(5, 7), st.multi_torus(3)],
    ids=["octahedron", "icosahedron", "ico2", "torus", "genus3"],
)  # fmt: skip
def test_closed_mesh_counts_orientation_and_rows(mesh):
    faces, n = mesh
    new, s = loop_operator(faces, n)
    e = n_edges(faces)
    assert new.shape == (4 * faces.shape[0], 3) and new.dtype == np.int64
    assert s.shape == (n + e, n)
    assert_stochastic(s)
    assert_closed_oriented_manifold(new)
    # Same faces and vertex numbering as the midpoint subdivision of the test strategies.
    ref_faces, ref_n = st.subdivide(faces, n)
    assert ref_n == n + e
    np.testing.assert_array_equal(new, ref_faces)
    # Euler characteristic kept.
    assert (n + e) - n_edges(new) + new.shape[0] == n - e + faces.shape[0]


def test_regular_and_odd_stencils():
    faces, n = st.grid_torus(6, 6)  # every vertex has valence 6
    _, s = loop_operator(faces, n)
    even = s[:n].toarray()
    np.testing.assert_allclose(np.diag(even), 10 / 16)
    off = even - np.diag(np.diag(even))
    assert ((off == 0) | np.isclose(off, 1 / 16)).all()
    assert ((off > 0).sum(axis=1) == 6).all()
    odd = s[n:].toarray()
    assert ((odd > 0).sum(axis=1) == 4).all()
    assert np.allclose(np.sort(odd, axis=1)[:, -4:], [1 / 8, 1 / 8, 3 / 8, 3 / 8])


@pytest.mark.parametrize("weights", ["loop", "warren"])
def test_even_weights_at_irregular_vertices(weights):
    faces, n = st.octahedron()  # valence 4
    _, s = loop_operator(faces, n, weights=weights)
    beta = (5 / 8 - (3 / 8 + np.cos(2 * np.pi / 4) / 4) ** 2) / 4 if weights == "loop" else 3 / 32
    even = s[:n].toarray()
    np.testing.assert_allclose(np.diag(even), 1 - 4 * beta)
    assert np.isclose(even[0, 2], beta) and even[0, 1] == 0  # 0 and 1 are antipodal


def test_sphere_stays_near_sphere_and_outward():
    faces, n, p = sphere_mesh(2)
    for levels in (1, 2, 3):
        new, s = subdivide(faces, n, levels)
        q = s @ p
        r = np.linalg.norm(q, axis=1)
        assert r.max() <= 1 + 1e-12  # convex combinations of points on the unit sphere
        assert r.min() > 0.97
        assert signed_volume(q, new) > 0  # still outward: orientation kept
        assert_closed_oriented_manifold(new)


def test_boundary_rules_on_grid():
    nx, ny = 5, 4
    faces, n = st.grid(nx, ny)
    p = grid_positions(nx, ny)
    new, s = loop_operator(faces, n)
    assert_stochastic(s)
    assert new.shape[0] == 4 * faces.shape[0]
    d = directed_edges(new)
    assert np.unique(d, axis=0).shape[0] == d.shape[0]  # orientation kept, manifold
    q = s @ p
    on_boundary = (p[:, 0] == 0) | (p[:, 0] == nx) | (p[:, 1] == 0) | (p[:, 1] == ny)
    interior_even = ~on_boundary
    # Regular interior vertices of a planar regular grid stay put (symmetric stencil).
    np.testing.assert_allclose(q[:n][interior_even], p[interior_even], atol=1e-12)
    # Every odd vertex of this grid lies at its edge midpoint (boundary: 1/2, 1/2; interior:
    # the 1/8 wings are symmetric about the midpoint).
    mids = midpoint_positions(faces, n, p)[n:]
    np.testing.assert_allclose(q[n:], mids, atol=1e-12)
    # Boundary even vertices: 3/4 self + 1/8 each boundary neighbour, nothing from inside.
    rows = s[:n][on_boundary].toarray()
    assert (rows[:, ~on_boundary] == 0).all()
    assert np.allclose(rows[np.arange(rows.shape[0]), np.flatnonzero(on_boundary)], 3 / 4)
    assert ((rows > 0).sum(axis=1) == 3).all()
    # A straight boundary side stays straight; the square's corners are cut (B-spline rule).
    side = (p[:, 1] == 0) & (p[:, 0] > 0) & (p[:, 0] < nx)
    np.testing.assert_allclose(q[:n][side], p[side], atol=1e-12)
    np.testing.assert_allclose(q[0], [1 / 8, 1 / 8, 0])
    # Odd vertices of boundary edges: exactly two weights of 1/2.
    odd = s[n:].toarray()
    two = (odd > 0).sum(axis=1) == 2
    assert two.sum() == 2 * (nx + ny)
    assert np.allclose(odd[two][odd[two] > 0], 0.5)


def test_matches_trimesh_loop_on_every_frame():
    trimesh = pytest.importorskip("trimesh")
    rng = np.random.default_rng(3)
    cases = [
        st.subdivide(*st.icosahedron(), times=1),
        st.grid_torus(4, 5),
        st.multi_torus(2),
    ]
    # Closed meshes only: trimesh's boundary even rule also takes boundary vertices joined by an
    # interior edge as boundary neighbours (grid corners); the boundary rules are checked above.
    for faces, n in cases:
        frames = rng.normal(size=(3, n, 3))
        for levels in (1, 2):
            new, s = subdivide(faces, n, levels)
            stacked = (s @ frames.transpose(1, 0, 2).reshape(n, -1)).reshape(-1, 3, 3)
            for k in range(frames.shape[0]):
                per_frame = s @ frames[k]
                # Linearity: one product for all frames == one per frame.
                np.testing.assert_allclose(stacked[:, k, :], per_frame, atol=1e-12)
                ref_v, ref_f = trimesh.remesh.subdivide_loop(frames[k], faces, iterations=levels)
                assert ref_f.shape == new.shape
                np.testing.assert_allclose(sort_rows(per_frame), sort_rows(ref_v), atol=1e-9)


def test_levels_compose():
    faces, n = st.grid_torus(3, 4)
    f1, s1 = loop_operator(faces, n)
    f2, s2 = loop_operator(f1, s1.shape[0])
    f, s = subdivide(faces, n, 2)
    np.testing.assert_array_equal(f, f2)
    np.testing.assert_allclose((s - s2 @ s1).toarray(), 0, atol=1e-15)
    f0, s0 = subdivide(faces, n, 0)
    np.testing.assert_array_equal(f0, faces)
    assert (s0 != sp.identity(n)).nnz == 0
    assert subdivide(faces, n, 3)[0].shape[0] == 64 * faces.shape[0]


def test_nonmanifold_vertex_is_a_corner():
    faces, n = st.touching_at_vertex(st.octahedron(), st.icosahedron())
    new, s = loop_operator(faces, n)
    assert_stochastic(s)
    row = s[0].toarray().ravel()
    assert row[0] == 1 and row.sum() == 1  # the pinch point stays put
    assert s[1].nnz > 1  # ordinary vertices are smoothed


def test_fins_and_isolated_vertices():
    faces, n = st.subdivide(*st.octahedron(), times=1)
    rng = np.random.default_rng(0)
    faces, n = st.add_fins(faces, n, rng, 3)
    faces, n = st.add_isolated(faces, n, rng, 2)
    new, s = loop_operator(faces, n)
    assert_stochastic(s)
    unused = np.setdiff1d(np.arange(n), faces)
    assert unused.size == 2
    for v in unused:
        assert s[v].nnz == 1 and s[v, v] == 1


@settings(max_examples=60)
@given(st.meshes())
def test_any_mesh_gives_a_convex_operator(mesh):
    faces, n = mesh
    new, s = loop_operator(faces, n)
    assert s.shape == (n + n_edges(faces), n)
    assert_stochastic(s)
    assert new.shape == (4 * faces.shape[0], 3)
    assert new.min() >= 0 and new.max() < s.shape[0]
    # Each input face's children keep its corners in place and orientation.
    t = faces.shape[0]
    np.testing.assert_array_equal(new[:t, 0], faces[:, 0])
    np.testing.assert_array_equal(new[t : 2 * t, 1], faces[:, 1])
    np.testing.assert_array_equal(new[2 * t : 3 * t, 2], faces[:, 2])


def test_empty_and_bad_input():
    new, s = loop_operator(np.zeros((0, 3), np.int64), 4)
    assert new.shape == (0, 3) and s.shape == (4, 4) and (s != sp.identity(4)).nnz == 0
    with pytest.raises(ValueError, match=r"\(T, 3\)"):
        loop_operator(np.zeros((3, 4), np.int64), 5)
    with pytest.raises(ValueError, match="outside"):
        loop_operator(np.array([[0, 1, 5]]), 5)
    with pytest.raises(ValueError, match="outside"):
        loop_operator(np.array([[0, -1, 2]]), 5)
    with pytest.raises(ValueError, match="weights"):
        loop_operator(np.array([[0, 1, 2]]), 3, weights="catmull")
    with pytest.raises(ValueError, match="levels"):
        subdivide(np.array([[0, 1, 2]]), 3, -1)


def test_large_input_smoke():
    faces, n = st.grid_torus(250, 250)  # 125k faces; 700k faces run in seconds (benchmarked)
    new, s = loop_operator(faces, n)
    assert new.shape[0] == 4 * faces.shape[0]
    assert s.shape[0] == n + 3 * n


# ----------------------------------------------------------------------------- frames
def test_ping_pong_indices():
    np.testing.assert_array_equal(ping_pong_indices(4, 3), [0, 1, 2])
    np.testing.assert_array_equal(ping_pong_indices(4, 4), [0, 1, 2, 3])
    np.testing.assert_array_equal(
        ping_pong_indices(4, 11), [0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2]
    )
    np.testing.assert_array_equal(ping_pong_indices(1, 3), [0, 0, 0])
    np.testing.assert_array_equal(ping_pong_indices(2, 5), [0, 1, 0, 1, 0])
    idx = ping_pong_indices(48, 200)
    assert idx.shape == (200,) and idx.min() == 0 and idx.max() == 47
    assert (np.abs(np.diff(idx)) == 1).all()  # no frame held at the turns
    with pytest.raises(ValueError):
        ping_pong_indices(0, 3)


# ----------------------------------------------------------------------------- store
def _small_animation(n_frames=5, seed=1):
    faces, n = st.subdivide(*st.octahedron(), times=1)
    rng = np.random.default_rng(seed)
    base = midpoint_positions(*st.octahedron(), OCTA_POSITIONS)
    v = base[None] + 0.05 * rng.normal(size=(n_frames, n, 3))
    return v.astype(np.float32), faces


@pytest.mark.parametrize(
    "frames, compression", [(None, "zstd"), (3, "none"), (12, "zstd")]
)
def test_store_matches_dense(tmp_path, frames, compression):
    zarr = pytest.importorskip("zarr")
    verts, faces = _small_animation()
    src = write_npz(tmp_path / "in.npz", verts, faces)
    out = tmp_path / "out.zarr"
    levels, chunk = 2, 7  # many chunks, the last one partial
    meta = write_subdivided_store(
        src, out, levels, frames=frames, chunk_vertices=chunk, compression=compression
    )
    new_faces, s = subdivide(faces, verts.shape[1], levels)
    idx = ping_pong_indices(verts.shape[0], frames or verts.shape[0])
    dense = np.stack([s @ verts[i].astype(np.float64) for i in idx]).astype(np.float32)
    n_f, n_v, n_t = dense.shape[0], dense.shape[1], new_faces.shape[0]
    assert n_v % chunk != 0

    g = zarr.open_group(str(out), mode="r")
    assert g.metadata.zarr_format == 3
    attr = g.attrs[STORE_KEY]
    assert attr == meta
    assert attr["version"] == 1 and attr["complete"] is True
    assert (attr["frames"], attr["vertices"], attr["triangles"]) == (n_f, n_v, n_t)
    assert attr["chunk_vertices"] == chunk and f"{levels} level" in attr["source"]
    if frames and frames > verts.shape[0]:
        assert "ping-pong" in attr["source"]
    v = g["vertices"]
    assert v.dtype == np.float32 and v.shape == (n_f, n_v, 3) and v.chunks == (n_f, chunk, 3)
    np.testing.assert_array_equal(v[...], dense)
    fz = g["faces"]
    assert fz.dtype == np.int64 and fz.shape == (n_t, 3)
    np.testing.assert_array_equal(fz[...], new_faces)
    # Nothing but the store in the directory (the temporary was renamed).
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.npz", "out.zarr"]
    meta_json = json.loads((out / "zarr.json").read_text())
    assert meta_json["attributes"][STORE_KEY]["complete"] is True


def test_store_zero_levels_is_the_input(tmp_path):
    zarr = pytest.importorskip("zarr")
    verts, faces = _small_animation(3)
    src = write_npz(tmp_path / "in.npz", verts, faces)
    write_subdivided_store(src, tmp_path / "o.zarr", 0, chunk_vertices=4)
    g = zarr.open_group(str(tmp_path / "o.zarr"), mode="r")
    np.testing.assert_array_equal(g["vertices"][...], verts)
    np.testing.assert_array_equal(g["faces"][...], faces)


def test_store_caps_chunk_and_stores_every_chunk(tmp_path):
    zarr = pytest.importorskip("zarr")
    verts, faces = _small_animation(2)
    src = write_npz(tmp_path / "in.npz", np.zeros_like(verts), faces)  # all chunks == fill
    out = tmp_path / "o.zarr"
    meta = write_subdivided_store(src, out, 1, chunk_vertices=10**6)
    g = zarr.open_group(str(out), mode="r")
    n_v = meta["vertices"]
    assert meta["chunk_vertices"] == n_v and g["vertices"].chunks == (2, n_v, 3)
    write_subdivided_store(src, out, 1, chunk_vertices=5, overwrite=True)
    v = zarr.open_group(str(out), mode="r")["vertices"]
    assert v.nchunks_initialized == v.nchunks == -(-n_v // 5)
    assert v.metadata.dimension_names == ("frame", "vertex", "axis")


def test_store_refuses_existing_output_and_bad_input(tmp_path):
    verts, faces = _small_animation(2)
    src = write_npz(tmp_path / "in.npz", verts, faces)
    out = tmp_path / "o.zarr"
    write_subdivided_store(src, out, 1)
    with pytest.raises(OutputExistsError):
        write_subdivided_store(src, out, 1)
    write_subdivided_store(src, out, 1, frames=4, overwrite=True)
    with pytest.raises(InputError):
        write_subdivided_store(tmp_path / "missing.npz", tmp_path / "x.zarr", 1)
    with pytest.raises(ValueError, match="chunk_vertices"):
        write_subdivided_store(src, tmp_path / "y.zarr", 1, chunk_vertices=0)
    with pytest.raises(ValueError, match="frames"):
        write_subdivided_store(src, tmp_path / "y.zarr", 1, frames=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.npz", "o.zarr"]


def test_cli(tmp_path, capsys):
    verts, faces = _small_animation(4)
    src = write_npz(tmp_path / "in.npz", verts, faces)
    out = tmp_path / "o.zarr"
    rc = main([str(src), str(out), "--levels", "1", "--frames", "6", "--chunk-vertices", "9"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "6 frames" in text and f"{4 * faces.shape[0]} triangles" in text and "GB" in text
    assert main([str(src), str(out), "--levels", "1"]) == 2
    assert "exists" in capsys.readouterr().err


# ----------------------------------------------------------------------------- real data
def test_dance_one_level():
    path = DATA / "dance" / "dance.npz"
    if not path.is_file():
        pytest.skip(f"real data set not available: {path} is absent")
    with np.load(path) as z:
        faces, verts = z["faces"], z["vertices"]
    assert verts.shape[1] == 7061
    new, s = loop_operator(faces, verts.shape[1])
    # V + E = 7061 + 21177 (closed genus 0: E = 3 T / 2, V - E + T = 2).
    assert s.shape == (28238, 7061)
    assert new.shape == (4 * faces.shape[0], 3)
    assert_stochastic(s)
    assert_closed_oriented_manifold(new)
    q = s @ verts[0].astype(np.float64)
    lo, hi = verts[0].min(axis=0), verts[0].max(axis=0)
    assert (q >= lo - 1e-6).all() and (q <= hi + 1e-6).all()
