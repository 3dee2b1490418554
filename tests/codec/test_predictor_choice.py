"""The default profile's predictor: adaptive parallelogram weights where they code the patches in
fewer bytes than the plain average, the plain average where they do not (the header says which)."""

import numpy as np

from coddyac_batch.archive import read_archive
from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec import decoder
from coddyac_batch.codec.ratecontrol.sample import samples_every_patch
from coddyac_batch.codec.readers import v5
from coddyac_batch.codec.settings import Settings
from coddyac_batch.patches import patch_coding
from coddyac_batch.testing.sample import sample_animation
from pipelines.compress import compress
from tests.shared_data import load_dataset


def _residual_bytes(contents, predictor: str) -> int:
    """Bytes of every patch's residual stream if the archive's coefficients were coded with
    ``predictor``."""
    quantized, _, _ = decoder.coefficients(contents)
    _, pieces = v5.mesh(contents, "archive")
    sizes = [cell.basis_size for cell in header_cells(contents.header) for _ in range(cell.patches)]
    total = 0
    for (faces, owned), n in zip(pieces, sizes):
        coding = patch_coding(faces, owned, predictor)
        total += len(coding.residual_stream(quantized[coding.owned, :n].astype(np.int64)))
    return total


def _compress(vertices, faces, settings, tmp_path):
    np.savez(tmp_path / "in.npz", vertices=vertices, faces=faces)
    compress(tmp_path / "in.npz", tmp_path / "a.zarr", settings)
    return read_archive(tmp_path / "a.zarr")


def _check_choice(contents):
    chosen = contents.header["predictor"]
    other = {"weighted-parallelogram": "multi-parallelogram", "multi-parallelogram": "weighted-parallelogram"}[chosen]
    # A mesh smaller than the rate sample: the choice saw every patch.
    assert samples_every_patch(contents.header["vertices"])
    assert _residual_bytes(contents, chosen) <= _residual_bytes(contents, other)
    return chosen


def test_the_weights_are_chosen_where_they_pay(tmp_path):
    vertices, faces = sample_animation(24)
    contents = _compress(vertices, faces, Settings(target_kg=0.3), tmp_path)
    assert _check_choice(contents) == "weighted-parallelogram"


def test_the_plain_average_is_chosen_where_the_weights_do_not_pay(tmp_path):
    # elephant_gallop at KG 2 (13 coefficients): the weights learn too little to pay.
    vertices, faces = load_dataset("elephant_gallop")
    contents = _compress(vertices, faces, Settings(target_kg=2.0), tmp_path)
    assert _check_choice(contents) == "multi-parallelogram"


def test_the_paper_profile_keeps_its_single_parallelogram(tmp_path):
    vertices, faces = sample_animation(12)
    contents = _compress(vertices, faces, Settings(profile="paper", target_kg=1.0), tmp_path)
    assert contents.header["predictor"] == "parallelogram"
