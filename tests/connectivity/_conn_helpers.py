"""Checks shared by the connectivity tests."""

from __future__ import annotations

import numpy as np

from coddyac_batch.connectivity import (
    decode_connectivity,
    decode_vertex_order,
    encode_connectivity,
    encode_vertex_order,
    restore_faces,
)
from coddyac_batch.testing.compare import canonical_faces

FIELDS = (
    "n_decoded",
    "is_dummy",
    "traversal_faces",
    "prediction_triples",
    "flips",
    "extra_faces",
    "n_faces",
    "n_components",
    "n_isolated",
)


def assert_same_decoded(a, b) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype, name
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            assert x == y, name


def check_triples(dec) -> None:
    """Prediction triples name earlier non-dummy vertices, and really are gate + opposite."""
    tri = dec.prediction_triples
    v = np.arange(dec.n_decoded)
    ok = tri >= 0
    assert np.all(tri >= -1)
    assert np.all(np.where(ok, tri < v[:, None], True)), "triple names a later vertex"
    assert not np.any(dec.is_dummy[tri[ok]]), "triple names a dummy"
    assert np.all(tri[dec.is_dummy] == -1)
    f = dec.traversal_faces
    cyc = set()
    for a, b, c in f.tolist():
        cyc.update([(a, b, c), (b, c, a), (c, a, b)])
    for x in np.flatnonzero(np.all(ok[:, :2], axis=1)):
        a, b, o = tri[x].tolist()
        assert (x, a, b) in cyc, f"vertex {x} not created in triangle ({x}, {a}, {b})"
        if o >= 0:
            assert (b, a, o) in cyc, f"no decoded triangle ({b}, {a}, {o}) across gate of {x}"
    # Gate ends or opposite vertices that are dummies give partial triples; (a, -1, -1) can only
    # be the second vertex of a component's first triangle (a dummy is never next to a dummy),
    # and (-1, -1, -1) on a traversal vertex only its first.
    one = ok[:, 0] & ~ok[:, 1] & ~ok[:, 2]
    assert np.all(tri[one, 0] == v[one] - 1)
    none = ~ok.any(axis=1) & ~dec.is_dummy
    none[dec.n_decoded - dec.n_isolated :] = False
    assert np.count_nonzero(none) == dec.n_components == np.count_nonzero(one)


def round_trip(faces, n_vertices):
    """Encode, decode and restore; assert exactness. Returns the encoding."""
    enc = encode_connectivity(faces, n_vertices)
    dec = decode_connectivity(enc.stream)
    assert_same_decoded(enc.decoded, dec)
    order = encode_vertex_order(enc.decoded_to_original, n_vertices)
    d2o = decode_vertex_order(order, dec, n_vertices)
    np.testing.assert_array_equal(d2o, enc.decoded_to_original)
    np.testing.assert_array_equal(d2o < 0, dec.is_dummy)
    assert set(d2o[d2o >= 0].tolist()) == set(range(n_vertices))
    restored = restore_faces(dec, d2o)
    assert restored.shape == (len(faces), 3)
    np.testing.assert_array_equal(canonical_faces(restored), canonical_faces(faces))
    check_triples(dec)
    return enc
