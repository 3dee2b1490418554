"""Rate and error targets beside --target-kg: a bit budget (--target-bpvf) and a bound on every
vertex's distance (--max-error). Each is checked on the archive as written, independently of the
numbers the encoder reports."""

from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.archive import read_archive, stored_bits
from coddyac_batch.codec import decoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import InputError
from coddyac_batch.testing.sample import sample_animation
from pipelines.compress import compress
from tests.shared_data import dataset_names, load_dataset

#: How close a bit target's archive comes to it (the issue asks 3%).
BPVF_TOLERANCE = 0.03


def _compress(vertices, faces, settings, path: Path):
    npz = path.with_suffix(".npz")
    if not npz.exists():
        np.savez(npz, vertices=vertices, faces=faces)
    compress(npz, path, settings)
    contents = read_archive(path)
    bpvf = stored_bits(path, contents=contents)["total"] / (vertices.shape[0] * vertices.shape[1])
    return contents, bpvf


def _largest_distance(vertices, contents) -> float:
    decoded, _ = decoder.decode(contents)
    return float(np.sqrt(((decoded.astype(np.float64) - vertices) ** 2).sum(axis=2)).max())


@pytest.fixture(scope="module")
def sample():
    return sample_animation(24)


@pytest.mark.parametrize("bpvf", [1.5, 3.0, 6.0])
def test_a_bit_target_is_met_within_three_percent(sample, bpvf, tmp_path):
    vertices, faces = sample
    contents, achieved = _compress(vertices, faces, Settings(target_bpvf=bpvf), tmp_path / "a.zarr")
    assert abs(achieved - bpvf) <= BPVF_TOLERANCE * bpvf, achieved
    assert contents.header["target"] == {"bpvf": bpvf}


def test_more_bits_give_a_smaller_error(sample, tmp_path):
    vertices, faces = sample
    errors = [_compress(vertices, faces, Settings(target_bpvf=r), tmp_path / f"{r}.zarr")[0].header["error"]["kg"]
              for r in (1.5, 3.0, 6.0)]
    assert errors[0] > errors[1] > errors[2]


def test_a_bit_target_below_what_the_mesh_takes_is_refused(sample, tmp_path):
    vertices, faces = sample
    with pytest.raises(InputError, match="too few"):
        _compress(vertices, faces, Settings(target_bpvf=0.01), tmp_path / "a.zarr")
    assert not (tmp_path / "a.zarr").exists()


def test_a_max_error_bounds_every_vertex_of_every_frame(sample, tmp_path):
    vertices, faces = sample
    plain, _ = _compress(vertices, faces, Settings(target_kg=1.0), tmp_path / "plain.zarr")
    bound = 0.4 * plain.header["error"]["max_error"]
    bounded, _ = _compress(vertices, faces, Settings(target_kg=1.0, max_error=bound), tmp_path / "bounded.zarr")
    assert _largest_distance(vertices, plain) > bound  # the bound is not met by the KG target alone
    assert _largest_distance(vertices, bounded) <= bound
    assert bounded.header["error"]["max_error"] <= bound
    assert bounded.header["error"]["kg"] <= 1.0
    assert bounded.header["target"] == {"kg": 1.0, "max_error": bound}


def test_a_max_error_the_kg_target_already_meets_changes_nothing(sample, tmp_path):
    vertices, faces = sample
    plain, _ = _compress(vertices, faces, Settings(target_kg=1.0), tmp_path / "plain.zarr")
    loose = 2 * plain.header["error"]["max_error"]
    bounded, _ = _compress(vertices, faces, Settings(target_kg=1.0, max_error=loose), tmp_path / "loose.zarr")
    assert bounded.header["cells"] == plain.header["cells"]


def test_a_max_error_below_float32_rounding_is_refused(sample, tmp_path):
    vertices, faces = sample
    with pytest.raises(InputError, match="float32 rounding"):
        _compress(vertices, faces, Settings(max_error=1e-9), tmp_path / "a.zarr")


@pytest.mark.parametrize("kwargs", [dict(target_bpvf=1.0, step=0.1), dict(target_bpvf=1.0, max_error=0.1),
                                    dict(max_error=0.1, step=0.1), dict(target_bpvf=0), dict(max_error=-1)])
def test_contradicting_targets_are_refused(kwargs):
    with pytest.raises(ValueError):
        Settings(**kwargs)


def test_the_header_records_what_was_asked():
    assert Settings().target() == {"kg": 0.5}
    assert Settings(target_kg=0.3, max_error=0.01, basis_size=12).target() == {"kg": 0.3, "max_error": 0.01,
                                                                             "basis_size": 12}
    assert Settings(target_bpvf=2.0).target() == {"bpvf": 2.0}


# The shared data sets: a bit target within 3%, a max error that holds.
@pytest.mark.parametrize("name", dataset_names() or ["dance"])
def test_shared_data_meets_a_bit_target(name, tmp_path):
    vertices, faces = load_dataset(name)
    # 1 bpvf, or more where the archive's metadata (about 12 kbit, estimated) would be over a
    # quarter of it: on a 290-vertex, 18-frame set, 1 bpvf is 5 kbit.
    target = max(1.0, 4 * 12_000 / (vertices.shape[0] * vertices.shape[1]))
    _, achieved = _compress(vertices, faces, Settings(target_bpvf=target), tmp_path / "a.zarr")
    assert abs(achieved - target) <= BPVF_TOLERANCE * target, (target, achieved)


@pytest.mark.parametrize("name", dataset_names() or ["dance"])
def test_shared_data_meets_a_max_error(name, tmp_path):
    vertices, faces = load_dataset(name)
    plain, _ = _compress(vertices, faces, Settings(), tmp_path / "plain.zarr")
    bound = 0.5 * plain.header["error"]["max_error"]  # half what the KG target alone gives
    contents, _ = _compress(vertices, faces, Settings(max_error=bound), tmp_path / "a.zarr")
    assert _largest_distance(vertices, contents) <= bound


def _high_rank_motion(frames: int = 100):
    """A 20 x 20 grid whose every vertex jitters on its own (1% of the extent a frame): a motion
    of full rank, whose low targets need more basis vectors than the 256 once allowed."""
    from coddyac_batch.testing.strategies import grid

    faces, n = grid(19, 19)
    u, v = np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 1, 20), indexing="ij")
    rest = np.stack([u.ravel(), v.ravel(), np.zeros(n)], axis=1)
    jitter = np.random.default_rng(7).normal(scale=0.01, size=(frames, n, 3))
    return (rest[None] + jitter).astype(np.float32), np.asarray(faces, dtype=np.int64)


def test_every_kg_target_is_met_on_a_motion_of_full_rank(tmp_path):
    vertices, faces = _high_rank_motion()
    errors = []
    for target in (0.5, 0.05, 0.005):
        contents, _ = _compress(vertices, faces, Settings(target_kg=target), tmp_path / f"{target}.zarr")
        kg = contents.header["error"]["kg"]
        assert kg <= target, (target, contents.header["error"])
        errors.append(kg)
    assert errors == sorted(errors, reverse=True), "the error falls with the target"
    assert contents.header["basis_size"] > 256, "beyond the cap this sequence once hit silently"


def test_a_target_that_cannot_be_met_is_refused_in_one_line(tmp_path):
    import subprocess
    import sys

    vertices, faces = _high_rank_motion(40)
    npz = tmp_path / "jitter.npz"
    np.savez(npz, vertices=vertices, faces=faces)
    command = Path(sys.executable).parent / "coddyac"
    proc = subprocess.run([str(command), "compress", str(npz), str(tmp_path / "out.zarr"), "--target-kg", "0.01",
                           "--basis", "3", "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "--target-kg 0.01 cannot be met with --basis 3: the closest reached is KG" in proc.stderr
    assert not (tmp_path / "out.zarr").exists()


#: Issue 27's sweep: targets from the coarsest to the near-lossless, on the sets of its baseline.
SWEEP_TARGETS = (5.0, 0.3, 0.005)


@pytest.mark.parametrize("name", ["dance", "chicken_crossing", "horse_gallop", "elephant_gallop", "cow"])
def test_every_kg_target_from_5_to_0005_is_met_on_the_shared_sets(name, tmp_path):
    """Each target met (within the header's rounding), and the error falls as the target does."""
    vertices, faces = load_dataset(name)
    errors = []
    for target in SWEEP_TARGETS:
        contents, _ = _compress(vertices, faces, Settings(target_kg=target), tmp_path / f"{target}.zarr")
        kg = contents.header["error"]["kg"]
        assert kg <= target * (1 + 1e-6), (name, target, kg)
        errors.append(kg)
    assert errors == sorted(errors, reverse=True), (name, errors)


def test_a_target_costing_more_than_the_floats_is_refused_in_one_line(tmp_path):
    """On a motion of full rank, KG 5e-8 would take 108 bits a vertex-frame, more than its float32
    frames: refused, nothing written; 5e-7 (95 bits, the faces' bytes beside them) is not."""
    import subprocess
    import sys

    from coddyac_batch.codec import encoder

    vertices, faces = _high_rank_motion(40)
    kept = encoder.encode(vertices, faces, Settings(target_kg=5e-7))
    assert 8 * encoder.coded_bytes(kept.contents) > 90 * vertices.shape[0] * vertices.shape[1]
    npz = tmp_path / "jitter.npz"
    np.savez(npz, vertices=vertices, faces=faces)
    command = Path(sys.executable).parent / "coddyac"
    out = tmp_path / "out.zarr"
    proc = subprocess.run([str(command), "compress", str(npz), str(out), "--target-kg", "5e-8", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "more than the frames as float32" in proc.stderr
    assert not out.exists()
