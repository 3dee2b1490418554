"""What the evaluate tests share: the built-in sample as an .npz, and one evaluation of it (two
KG targets and the default peers) into a directory, which the results, pictures and report tests
all read."""

import numpy as np
import pytest

from coddyac_batch.evaluate import evaluate
from coddyac_batch.testing.sample import sample_animation


@pytest.fixture(scope="session")
def sample(tmp_path_factory):
    """(path of the 16-frame sample .npz, its vertices)."""
    path = tmp_path_factory.mktemp("evaluate") / "sample.npz"
    v, f = sample_animation(16)
    np.savez(path, vertices=v, faces=f)
    return path, v


@pytest.fixture(scope="session")
def evaluated(sample, tmp_path_factory):
    """(results, out): two coddyac points, so that the report's player has a choice, and the peers."""
    out = tmp_path_factory.mktemp("evaluation")
    return evaluate(sample[0], kg=(1.0, 0.3), out=out), out
