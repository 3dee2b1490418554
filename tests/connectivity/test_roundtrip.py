"""Round trips of the connectivity coder on every kind of mesh the strategies draw."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coddyac_batch.connectivity import (
    clers_string,
    decode_connectivity,
    encode_connectivity,
    restore_faces,
)
from coddyac_batch.errors import InputError
from coddyac_batch.testing import strategies as ms
from tests.connectivity._conn_helpers import round_trip


@settings(max_examples=150)
@given(ms.meshes())
def test_round_trip_any_mesh(mesh):
    round_trip(*mesh)


@given(ms.closed_genus0_meshes())
def test_genus0_needs_no_explicit_offsets(mesh):
    enc = round_trip(*mesh)
    s = enc.stats
    assert s["n_X"] == 0 and s["n_M"] == 0 and s["n_D"] == 0
    assert enc.stats["ints_bytes"] == 0 and enc.decoded.n_components == 1


@given(ms.open_meshes())
def test_open_meshes_genus0_after_closing(mesh):
    # Capping holes of a planar domain keeps genus 0: no explicit offsets either.
    enc = round_trip(*mesh)
    assert enc.stats["n_M"] == 0 and enc.stats["n_X"] == 0


@given(ms.handle_meshes())
def test_handles(mesh):
    enc = round_trip(*mesh)
    f, n = mesh
    genus = (2 - (n - f.shape[0] * 3 // 2 + f.shape[0])) // 2
    assert genus >= 1
    assert enc.stats["n_M"] == genus  # one merge per handle
    assert enc.stats["n_D"] == 0 and enc.decoded.flips.sum() == 0


@given(ms.nonmanifold_meshes())
def test_nonmanifold(mesh):
    round_trip(*mesh)


def test_moebius_strip_is_cut():
    f, n = ms.moebius_strip(7)
    enc = round_trip(f, n)
    assert enc.decoded.flips.any()  # one face had to turn to agree with its neighbours


def test_touching_closed_surfaces_split_the_shared_vertex():
    f, n = ms.touching_at_vertex(ms.octahedron(), ms.icosahedron())
    enc = round_trip(f, n)
    assert enc.stats["n_split_copies"] == 1
    assert enc.decoded.n_components == 2
    assert np.count_nonzero(enc.decoded_to_original == 0) == 2


def test_defects_become_extra_faces():
    f, n = ms.octahedron()
    soup = np.concatenate([f, [[0, 0, 1], [2, 2, 2], f[3][::-1], np.roll(f[5], 1)]])
    enc = round_trip(soup, n + 2)  # two isolated vertices too
    assert enc.decoded.extra_faces.shape == (4, 3)
    assert enc.decoded.n_isolated == 2


def test_only_extra_faces():
    f = np.array([[0, 0, 1], [1, 2, 1], [3, 3, 3], [0, 0, 1]])
    enc = round_trip(f, 4)
    assert enc.symbols.size == 0 and enc.decoded.extra_faces.shape == (4, 3)
    assert enc.decoded.n_isolated == 4


def test_sparse_vertex_ids():
    # few faces on huge, sparse ids take the compacting path of the preprocessing
    f = np.array([[5, 100000, 300000], [100000, 5, 7]])
    enc = round_trip(f, 300001)
    assert enc.decoded.n_isolated == 300001 - 4


def test_empty_and_isolated_only():
    for n in (0, 1, 5):
        enc = round_trip(np.zeros((0, 3), np.int64), n)
        assert enc.decoded.n_decoded == n and enc.symbols.size == 0


def test_single_triangle_and_orders():
    enc = round_trip(np.array([[0, 1, 2]]), 3)
    assert clers_string(enc.symbols) == "DRE"
    f, n = ms.octahedron()
    assert set(clers_string(encode_connectivity(f, n).symbols)) <= set("CLERS")


def test_decoded_ids_follow_creation_order():
    f, n = ms.subdivide(*ms.icosahedron(), times=2)
    enc = encode_connectivity(f, n)
    tf = enc.decoded.traversal_faces
    # Each vertex first appears in the face order exactly when it is created.
    first_seen = np.unique(tf.ravel(), return_index=True)[1] // 3
    assert np.all(np.diff(first_seen) >= 0)


@pytest.mark.parametrize(
    "faces, n, exc",
    [
        (np.zeros((3, 2), np.int64), 3, ValueError),
        (np.zeros((3,), np.int64), 3, ValueError),
        (np.zeros((1, 3), np.float64), 3, ValueError),
        (np.array([[0, 1, 3]]), 3, InputError),
        (np.array([[0, -1, 2]]), 3, InputError),
    ],
)
def test_bad_input(faces, n, exc):
    with pytest.raises(exc):
        encode_connectivity(faces, n)


def test_more_faces_than_the_int32_corner_tables_hold_are_refused_before_any_allocation():
    # A zero-stride view: 179 million faces that take no memory.
    faces = np.broadcast_to(np.array([[0, 1, 2]], np.int64), ((2**31 - 1) // 12 + 1, 3))
    with pytest.raises(InputError, match="at most 178956970"):
        encode_connectivity(faces, 3)


def test_restore_faces_checks_shape():
    f, n = ms.octahedron()
    enc = encode_connectivity(f, n)
    with pytest.raises(ValueError):
        restore_faces(enc.decoded, enc.decoded_to_original[:-1])
    dec = decode_connectivity(enc.stream)
    assert restore_faces(dec, enc.decoded_to_original).dtype == np.int64


@given(st.integers(3, 40), st.integers(3, 40))
def test_grid_torus_sizes(nx, ny):
    round_trip(*ms.grid_torus(nx, ny))
