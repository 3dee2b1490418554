"""Recursive geodesic bisection of the mesh into patches (coddyac_batch.patches.partition)."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph

from coddyac_batch.patches import _kernels as kernels
from coddyac_batch.patches.partition import Partition, _adjacency, _assign, _bisect, bisection_cells, partition
from coddyac_batch.testing.strategies import (
    concat,
    grid,
    meshes,
    octahedron,
    shuffle_vertices,
)


# ----------------------------------------------------------------------------- slow references
def neighbours(faces: np.ndarray, n: int) -> list[list[int]]:
    """Sorted distinct neighbours of every vertex along the triangle edges."""
    adj = [set() for _ in range(n)]
    for f in faces.tolist():
        for k in range(3):
            a, b = f[k], f[(k + 1) % 3]
            if a != b:
                adj[a].add(b)
                adj[b].add(a)
    return [sorted(s) for s in adj]


def bfs_reference(adj, source: int, members: set) -> tuple[dict, list]:
    """Hops from ``source`` within ``members``, and the visiting order."""
    dist, order, todo = {source: 0}, [source], deque([source])
    while todo:
        v = todo.popleft()
        for w in adj[v]:
            if w in members and w not in dist:
                dist[w] = dist[v] + 1
                order.append(w)
                todo.append(w)
    return dist, order


def bisect_reference(faces: np.ndarray, n: int, n_patches: int) -> np.ndarray:
    """The bisection as specified in the partition docstring, one list operation at a time."""
    adj = neighbours(faces, n)
    cell = np.full(n, -1, dtype=np.int64)
    next_cell = 0

    def geodesic(order: list, dist0: dict) -> list:
        members = set(order)
        a = min(order, key=lambda v: (-dist0[v], v))
        da, _ = bfs_reference(adj, a, members)
        b = min(order, key=lambda v: (-da[v], v))
        db, _ = bfs_reference(adj, b, members)
        return sorted(order, key=lambda v: (da[v] - db[v], da[v], v))

    def split(ids: list, n_left: int) -> list:
        members, seen, comps = set(ids), set(), []
        for v in ids:
            if v not in seen:
                dist, order = bfs_reference(adj, v, members)
                seen.update(order)
                comps.append((min(order), order, dist))
        comps.sort(key=lambda c: c[0])
        out = []
        for _, order, dist in comps:
            if len(out) < n_left < len(out) + len(order):
                order = geodesic(order, dist)
            out += order
        return out

    def recurse(ids: list, k: int) -> None:
        nonlocal next_cell
        if k == 1:
            cell[ids] = next_cell
            next_cell += 1
            return
        n_left = int(np.floor(len(ids) * (k // 2) / k + 0.5))
        ids = split(ids, n_left)
        recurse(ids[:n_left], k // 2)
        recurse(ids[n_left:], k - k // 2)

    recurse(list(range(n)), n_patches)
    return cell


def assign_reference(cell: np.ndarray, faces: np.ndarray, n_patches: int):
    """Face patches and owners by the rules of the partition docstring."""
    face_patch = []
    for f in faces.tolist():
        face_patch.append(min(int(cell[v]) for v in f))
    counts = [{} for _ in range(len(cell))]
    for f, p in zip(faces.tolist(), face_patch):
        for v in set(f):
            counts[v][p] = counts[v].get(p, 0) + 1
    owner = []
    for v, cv in enumerate(counts):
        if not cv:
            owner.append(int(cell[v]))
            continue
        if int(cell[v]) in cv:
            owner.append(int(cell[v]))
            continue
        top = max(cv.values())
        owner.append(min(p for p, c in cv.items() if c == top))
    return np.array(owner, dtype=np.int64), np.array(face_patch, dtype=np.int64)


def ghosts_reference(faces: np.ndarray, owner: np.ndarray, face_patch: np.ndarray) -> int:
    return len({(p, v) for f, p in zip(faces.tolist(), face_patch.tolist()) for v in f if owner[v] != p})


def graph(faces: np.ndarray, n: int) -> sp.csr_matrix:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = e[e[:, 0] != e[:, 1]]
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return (a + a.T).tocsr()


def n_components(a: sp.csr_matrix, ids: np.ndarray) -> int:
    return csgraph.connected_components(a[ids][:, ids], directed=False)[0]


# ----------------------------------------------------------------------------- kernels
@st.composite
def random_graphs(draw):
    """Random triangles (repeated corners allowed) on n vertices, a vertex subset, a source in it."""
    n = draw(st.integers(1, 60))
    t = draw(st.integers(0, 80))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    faces = rng.integers(0, n, (t, 3)).astype(np.int64)
    members = rng.random(n) < draw(st.sampled_from([0.3, 0.7, 1.0]))
    source = draw(st.integers(0, n - 1))
    members[source] = True
    return faces, n, members, source


@given(random_graphs())
def test_adjacency_rows_are_the_sorted_distinct_neighbours(case):
    faces, n, _, _ = case
    indptr, indices = _adjacency(faces, n)
    assert indptr.dtype == np.int64 and indices.dtype == np.int32 and indptr[n] == len(indices)
    assert [indices[indptr[v]:indptr[v + 1]].tolist() for v in range(n)] == neighbours(faces, n)


@given(random_graphs())
def test_bfs_matches_scipy(case):
    faces, n, members, source = case
    indptr, indices = _adjacency(faces, n)
    tag = 8
    stamp = np.where(members, tag, 3).astype(np.int32)
    dist = np.full(n, -7, dtype=np.int32)
    queue = np.full(n + 2, -1, dtype=np.int32)
    count = kernels.bfs(indptr, indices, source, stamp, tag, dist, queue, 2)
    ids = np.flatnonzero(members)
    sub = graph(faces, n)[ids][:, ids]
    expected = csgraph.shortest_path(sub, unweighted=True, indices=int(np.searchsorted(ids, source)))
    reached = ids[np.isfinite(expected)]
    assert count == len(reached)
    assert sorted(queue[2:2 + count].tolist()) == reached.tolist()
    assert np.array_equal(dist[reached], expected[np.isfinite(expected)].astype(np.int32))
    assert np.all(stamp[reached] == tag + 1)
    rest_ids = np.setdiff1d(np.arange(n), reached)
    assert np.array_equal(stamp[rest_ids], np.where(members, tag, 3)[rest_ids])
    # Visiting order is by hops.
    assert np.all(np.diff(dist[queue[2:2 + count]]) >= 0)
    adj = neighbours(faces, n)
    assert queue[2:2 + count].tolist() == bfs_reference(adj, source, set(ids.tolist()))[1]


@given(meshes(), st.integers(1, 40))
def test_bisection_matches_the_reference(mesh, chunk):
    faces, n = mesh
    n_patches = max(1, -(-n // chunk))
    cell = _bisect(faces, n, n_patches)
    assert np.array_equal(cell, bisect_reference(faces, n, n_patches))


@given(meshes(), st.integers(1, 40))
def test_assignment_matches_the_reference(mesh, chunk):
    faces, n = mesh
    n_patches = max(1, -(-n // chunk))
    cell = _bisect(faces, n, n_patches)
    got = _assign(cell, faces, n_patches)
    owner, face_patch = assign_reference(cell, faces, n_patches)
    assert np.array_equal(got.face_patch, face_patch)
    assert np.array_equal(got.owner, owner)


@settings(deadline=None)
@given(meshes(), st.integers(1, 40), st.sampled_from([None, 12, 20]))
def test_bisection_on_two_threads_gives_the_serial_cells(mesh, chunk, max_tag):
    """The halves of the first cut bisected at once, on scratch of their own (large meshes), give
    the serial kernel's cells, also when the stamps run out and are cleared."""
    faces, n = mesh
    n_patches = max(1, -(-n // chunk))
    tags = {} if max_tag is None else {"max_tag": max_tag}
    serial = _bisect(faces, n, n_patches, parallel_from=n + 1, **tags)
    assert np.array_equal(_bisect(faces, n, n_patches, parallel_from=0, **tags), serial)
    assert np.array_equal(serial, bisect_reference(faces, n, n_patches))


def test_stamps_cleared_when_tags_run_out():
    faces, n = shuffle_vertices(*grid(12, 9), np.random.default_rng(3))
    assert np.array_equal(_bisect(faces, n, 13, max_tag=12), _bisect(faces, n, 13))


# ----------------------------------------------------------------------------- invariants
@given(meshes(), st.integers(1, 40))
def test_partition_invariants(mesh, chunk):
    faces, n = mesh
    part = partition(n, faces, chunk)
    n_patches = max(1, -(-n // chunk))
    assert part.n_patches == n_patches
    assert part.owner.dtype == np.int64 and part.owner.shape == (n,)
    assert part.face_patch.dtype == np.int64 and part.face_patch.shape == (len(faces),)
    assert np.all((part.owner >= 0) & (part.owner < n_patches))
    assert np.all((part.face_patch >= 0) & (part.face_patch < n_patches))
    # Every vertex owned by exactly one patch.
    owned = np.concatenate([part.owned(p) for p in range(n_patches)])
    assert np.array_equal(np.sort(owned), np.arange(n))
    assert np.concatenate([part.patch_faces(faces, p) for p in range(n_patches)]).size == len(faces)
    # Every referenced vertex is owned by a patch coding a face at it.
    at = {(int(v), int(p)) for f, p in zip(faces, part.face_patch) for v in f}
    for v in np.unique(faces):
        assert (int(v), int(part.owner[v])) in at
    # Each face is coded in the lowest cell of its corners.
    cell = _bisect(faces, n, n_patches) if n_patches > 1 else np.zeros(n, np.int32)
    sizes = np.bincount(cell, minlength=n_patches)
    assert sizes.max(initial=0) <= chunk and (n == 0 or sizes.min() >= 1)
    assert np.array_equal(part.face_patch, cell[faces].min(axis=1) if len(faces) else part.face_patch)
    # Unreferenced vertices stay in their cell.
    free = np.setdiff1d(np.arange(n), faces.ravel())
    assert np.array_equal(part.owner[free], cell[free])
    assert part.ghost_count(faces) == ghosts_reference(faces, part.owner, part.face_patch)


@given(meshes(), st.integers(1, 40))
def test_partition_is_deterministic(mesh, chunk):
    faces, n = mesh
    a = partition(n, faces, chunk)
    b = partition(n, faces.copy(), chunk)
    assert np.array_equal(a.owner, b.owner) and np.array_equal(a.face_patch, b.face_patch)


@given(meshes(), st.integers(1, 40), st.integers(0, 2 ** 16))
def test_partition_does_not_depend_on_the_order_of_faces_or_corners(mesh, chunk, seed):
    """Format version 5 cuts the faces the decoder restores, in their canonical order and with
    their corners rotated: the cut must be the same as the encoder's of the input's faces."""
    faces, n = mesh
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(faces))
    shuffled = np.roll(faces[perm], int(rng.integers(3)), axis=1)
    a = partition(n, faces, chunk)
    b = partition(n, shuffled, chunk)
    assert np.array_equal(a.owner, b.owner) and np.array_equal(a.face_patch[perm], b.face_patch)
    # What the encoder does: the cells of the input's faces, the restored faces assigned to them.
    c = partition(n, shuffled, chunk, cells=bisection_cells(n, faces, chunk))
    assert np.array_equal(c.owner, b.owner) and np.array_equal(c.face_patch, b.face_patch)


# ----------------------------------------------------------------------------- edge cases
def test_no_faces():
    part = partition(10, np.zeros((0, 3), np.int64), 3)
    assert part.n_patches == 4 and part.face_patch.shape == (0,)
    assert np.array_equal(part.owner, [0, 0, 0, 1, 1, 2, 2, 2, 3, 3])  # halves rounded up
    assert part.ghost_count(np.zeros((0, 3), np.int64)) == 0


def test_no_vertices():
    part = partition(0, np.zeros((0, 3), np.int64), 5)
    assert part.n_patches == 1 and part.owner.shape == (0,)


def test_one_patch():
    faces, n = grid(6, 6)
    part = partition(n, faces, n)
    assert part.n_patches == 1
    assert not part.owner.any() and not part.face_patch.any()
    assert part.ghost_count(faces) == 0


def test_one_vertex_per_patch():
    faces, n = grid(3, 4)
    part = partition(n, faces, 1)
    assert part.n_patches == n
    cell = _bisect(faces, n, n)
    assert np.array_equal(np.sort(cell), np.arange(n))
    for v in range(n):
        assert np.any(part.face_patch[np.any(faces == v, axis=1)] == part.owner[v])


def test_isolated_vertices_are_packed_by_id():
    # 3 isolated vertices before and after an octahedron; chunk 3: two cells of isolated ones.
    f, _ = octahedron()
    faces = f + 3
    part = partition(12, faces, 3)
    assert part.n_patches == 4
    assert part.owner[:3].tolist() == [0, 0, 0] and part.owner[9:].tolist() == [3, 3, 3]
    assert set(part.owner[3:9].tolist()) <= {1, 2}


def test_whole_components_are_not_cut_when_sizes_allow():
    faces, n = concat(*[octahedron()] * 50)
    part = partition(n, faces, 30)
    assert part.n_patches == 10 and part.ghost_count(faces) == 0
    assert np.array_equal(part.owner, np.arange(n) // 30)


def test_components_are_packed_whatever_the_numbering():
    faces, n = shuffle_vertices(*concat(*[octahedron()] * 40), np.random.default_rng(5))
    part = partition(n, faces, 24)
    # Each cut falls in at most one octahedron: 10 patches, at most 9 octahedra cut.
    inv = np.empty(n, np.int64)
    inv[faces.ravel()] = np.repeat(np.arange(len(faces)) // 8, 3)  # octahedron of each vertex
    assert part.n_patches == 10
    split = sum(len(set(part.owner[inv == c].tolist())) > 1 for c in range(40))
    assert split <= 9


@pytest.mark.parametrize("shuffle", [False, True])
@pytest.mark.parametrize("nx, ny", [(40, 40), (60, 25)])
def test_grid_halves_are_connected_with_a_short_border(nx, ny, shuffle):
    faces, n = grid(nx, ny)
    if shuffle:
        faces, n = shuffle_vertices(faces, n, np.random.default_rng(1))
    part = partition(n, faces, -(-n // 2))
    assert part.n_patches == 2
    a = graph(faces, n)
    for p in range(2):
        assert n_components(a, part.owned(p)) == 1
    # Equal cells; a patch also owns the few vertices of the other cell whose triangles are all
    # in it (the triangles straddling the border go to the lower cell).
    assert abs(len(part.owned(0)) - len(part.owned(1))) <= 4
    assert 0.5 * np.sqrt(n) <= part.ghost_count(faces) <= 2 * np.sqrt(n)


def test_grid_patches_are_connected_and_compact():
    faces, n = shuffle_vertices(*grid(64, 64), np.random.default_rng(2))
    chunk = 512
    part = partition(n, faces, chunk)
    a = graph(faces, n)
    cell = _bisect(faces, n, part.n_patches)
    for p in range(part.n_patches):
        assert n_components(a, np.flatnonzero(cell == p)) == 1
    owned = np.bincount(part.owner, minlength=part.n_patches)
    assert owned.max() <= chunk * 1.02
    # Square-ish cells: about 4 sqrt(chunk) border vertices each, ghosts about half of those.
    assert part.ghost_count(faces) <= part.n_patches * 3 * np.sqrt(chunk)


def limb_mesh(rng) -> tuple[np.ndarray, int]:
    """A long grid with a limb (a grid of a third of the vertices) hanging off the middle of one
    side at a single vertex, vertex ids shuffled."""
    body, nb = grid(80, 6)
    limb, nl = grid(15, 20)
    faces, n = concat((body, nb), (limb, nl))
    glue = np.arange(n)
    glue[nb + np.arange(21)] = 40 * 7 + 6  # limb column 0 -> one vertex mid-side of the body
    keep, faces = np.unique(glue[faces], return_inverse=True)
    return shuffle_vertices(faces.reshape(-1, 3), len(keep), rng)


@pytest.mark.parametrize("halves", [2, 3, 8])
def test_a_limb_is_cut_across_not_by_id(halves):
    # Both seeds lie at the ends of the body: d_a - d_b is constant along the limb, and the
    # first cut falls in it. Cut by id, its vertices would be scattered over both halves.
    faces, n = limb_mesh(np.random.default_rng(4))
    a = graph(faces, n)
    part = partition(n, faces, -(-n // halves))
    cell = _bisect(faces, n, part.n_patches)
    pieces = [n_components(a, np.flatnonzero(cell == p)) for p in range(part.n_patches)]
    assert max(pieces) <= 2
    assert part.ghost_count(faces) <= 25 * part.n_patches


def test_bad_arguments():
    faces, n = grid(2, 2)
    with pytest.raises(ValueError):
        partition(n, faces, 0)
    with pytest.raises(ValueError):
        partition(n - 1, faces, 2)
    with pytest.raises(ValueError):
        partition(n, faces - 1, 2)


def test_partition_api():
    faces, n = grid(5, 5)
    part = partition(n, faces, 10)
    assert isinstance(part, Partition)
    for p in range(part.n_patches):
        assert np.array_equal(part.owned(p), np.flatnonzero(part.owner == p))
        assert np.array_equal(part.patch_faces(faces, p), np.flatnonzero(part.face_patch == p))


@settings(max_examples=20, deadline=None)
@given(st.integers(2, 12), st.integers(2, 12), st.integers(1, 40))
def test_mesh_patches_sorts_once_what_a_scan_per_patch_finds(nx, ny, size):
    from coddyac_batch.patches import mesh_patches
    faces, n = grid(nx, ny)
    part = partition(n, faces, size)
    for p, (patch_faces, owned) in enumerate(mesh_patches(part, faces)):
        assert np.array_equal(patch_faces, faces[np.flatnonzero(part.face_patch == p)])
        assert np.array_equal(owned, np.flatnonzero(part.owner == p))
