"""Round trips and rates on the shared evaluation meshes (skipped when the data is absent)."""

from __future__ import annotations

import numpy as np
import pytest

from coddyac_batch.connectivity import encode_vertex_order
from tests.connectivity._conn_helpers import round_trip
from tests.shared_data import dataset_names, load_dataset

CLEAN_CLOSED = ("cow", "dance", "elephant_gallop")
DATASETS = dataset_names()


def _faces(name):
    vertices, faces = load_dataset(name, frames=1)
    return faces, vertices.shape[1]


@pytest.mark.parametrize("name", DATASETS or ["(no data)"])
def test_real_round_trip(name):
    if not DATASETS:
        pytest.skip("evaluation data ../shared/data is absent (it lives outside the repository)")
    faces, n = _faces(name)
    enc = round_trip(faces, n)
    bpt = 8 * len(enc.stream) / len(faces)
    assert bpt <= 2.0, f"{name}: {bpt:.3f} bits per triangle"
    if name.startswith("robot_expressive"):
        # repeated-index faces come back exactly as extra faces
        assert enc.decoded.extra_faces.shape[0] == 3


@pytest.mark.parametrize("name", CLEAN_CLOSED)
def test_clean_closed_rate(name):
    faces, n = _faces(name)
    enc = round_trip(faces, n)
    s = enc.stats
    assert s["n_X"] == s["n_M"] == s["n_D"] == 0 and enc.decoded.n_components == 1
    assert 8 * len(enc.stream) / len(faces) <= 2.0


@pytest.mark.parametrize("name", CLEAN_CLOSED)
def test_vertex_order_rate(name):
    faces, n = _faces(name)
    enc = round_trip(faces, n)
    coherent = 8 * len(encode_vertex_order(enc.decoded_to_original, n)) / n
    perm = np.random.default_rng(0).permutation(n)
    d2o = enc.decoded_to_original
    shuffled = 8 * len(encode_vertex_order(np.where(d2o >= 0, perm[d2o], -1), n)) / n
    assert coherent < np.log2(n)
    assert shuffled < np.log2(n) + 1.0
