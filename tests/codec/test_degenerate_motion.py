"""Animations with less motion than a basis could describe, and coordinates at extreme scales.

A quantized basis vector of little energy gets a coarse step and can round to nothing or to a
copy of another; an animation of few frames or rigid motion has fewer directions than the N a
target would like. Each must compress and decode within the target, never end in a traceback.
"""

import numpy as np
import pytest

from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.settings import Settings
from coddyac_batch.errors import InputError
from coddyac_batch.pca import Projection, eigenbasis, gram_chunk, gram_finalize
from coddyac_batch.pca.projection import MIN_INDEPENDENCE, independence
from coddyac_batch.pca.storage import STORED_INDEPENDENCE, encode_basis
from coddyac_batch.testing.strategies import grid, icosahedron, subdivide


def kg(original, decoded):
    """KG error straight from its definition (each frame's centroid repeated over its vertices)."""
    a = original.astype(np.float64)
    centred = a - a.mean(axis=1, keepdims=True)
    return 100 * np.linalg.norm(a - decoded) / np.linalg.norm(centred)


def _grid_animation(frames=12, motion=lambda xy, t: 0.3 * np.sin(t / 3) * xy[:, 0] ** 2):
    faces, _ = grid(9, 9)
    u = np.linspace(0.0, 1.0, 10)
    xy = np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
    vertices = np.array([np.c_[xy, motion(xy, t)] for t in range(frames)], dtype=np.float32)
    return vertices, faces


def _rotations(vertices, frames):
    out = []
    for f, angle in enumerate(np.linspace(0.0, 1.0, frames)):
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        out.append(vertices @ rotation.T + [0.5 * f, 0.0, 0.0])
    return np.array(out, dtype=np.float32)


def _shuffled_sphere(frames=12, seed=0):
    faces, n = subdivide(*icosahedron(), times=2)
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(n, 3))
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    frames = np.array([base * (1 + 0.1 * np.sin(t) * base[:, 2:3]) for t in range(frames)])
    order = rng.permutation(n)
    return np.ascontiguousarray(frames[:, order], dtype=np.float32), np.argsort(order)[faces]


def _cases():
    bend, faces = _grid_animation()
    static = np.repeat(bend[:1], 10, axis=0)
    few = np.repeat(bend[:1], 12, axis=0)
    few[:, 5, 2] += np.linspace(0.0, 1.0, 12, dtype=np.float32)
    few[:, 17, 0] -= np.linspace(0.0, 0.5, 12, dtype=np.float32)
    plane = np.repeat(np.c_[bend[0, :, :2], np.zeros(len(bend[0]))][None], 12, axis=0)
    plane[:, :, 0] *= np.linspace(1.0, 2.0, 12)[:, None]
    sphere, sphere_faces = _shuffled_sphere()
    return {
        "bending grid": (bend, faces),
        "rigid motion only": (_rotations(bend[3], 12), faces),
        "one frame": (bend[:1], faces),
        "two frames": (bend[:2], faces),
        "static mesh repeated": (static, faces),
        "motion on two vertices": (few, faces),
        "stretched plane": (plane.astype(np.float32), faces),
        "shuffled deforming sphere": (sphere, sphere_faces),
    }


CASES = _cases()


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("settings", [Settings(target_kg=0.5), Settings(target_kg=0.01),
                                      Settings(basis_size=20), Settings(profile="paper", basis_size=20)],
                         ids=["kg 0.5", "kg 0.01", "basis 20", "paper basis 20"])
def test_low_rank_motion_compresses_within_the_target(name, settings):
    vertices, faces = CASES[name]
    result = encoder.encode(vertices, faces, settings)
    decoded, _ = decoder.decode(result.contents)
    header = result.contents.header
    rank = eigenbasis(gram_finalize(gram_chunk(vertices), center=settings.profile == "default")[0]).rank
    assert 1 <= header["basis_size"] <= rank
    if settings.basis_size is None:
        assert kg(vertices, decoded) <= settings.target_kg
    assert np.isfinite(decoded).all()
    assert kg(vertices, decoded) == pytest.approx(result.error["kg"], rel=1e-6)


def test_a_basis_beyond_the_rank_of_the_motion_is_cut_to_that_rank():
    vertices, faces = CASES["bending grid"]  # z = a(t) x^2 over a fixed plane: few directions
    result = encoder.encode(vertices, faces, Settings(basis_size=20))
    assert result.contents.header["basis_size"] < 20


def test_a_column_that_would_round_away_gets_finer_steps():
    rows = 36
    basis = np.linalg.qr(np.random.default_rng(3).normal(size=(rows, 4)))[0]
    # The last column's step is so coarse that it would round to zero.
    steps = np.array([1e-3, 1e-3, 1e-3, 1.0])
    _, stored, _ = encode_basis(basis, steps)
    assert independence(stored).min() >= STORED_INDEPENDENCE
    Projection(stored, np.zeros(rows))  # the refit is well posed


def test_the_refit_refuses_a_dependent_basis():
    basis = np.linalg.qr(np.random.default_rng(4).normal(size=(12, 3)))[0]
    for broken in (np.c_[basis[:, :2], np.zeros(12)], np.c_[basis[:, :2], basis[:, 1]]):
        assert independence(broken)[-1] < MIN_INDEPENDENCE
        with pytest.raises(ValueError, match="column 2 of 3"):
            Projection(broken, np.zeros(12))


@pytest.mark.parametrize("power", [-98, -64, 64, 98])
def test_power_of_two_scales_code_the_same_values(power):
    vertices, faces = CASES["shuffled deforming sphere"]
    plain = encoder.encode(vertices, faces, Settings())
    scaled_input = vertices * np.float32(2.0 ** power)
    scaled = encoder.encode(scaled_input, faces, Settings())
    steps = [(c.basis_size, c.step) for c in header_cells(plain.contents.header)]
    assert [(c.basis_size, c.step) for c in header_cells(scaled.contents.header)] == \
        [(n, q * 2.0 ** power) for n, q in steps]
    for name in ("connectivity", "order", "basis", "patch_index"):
        assert bytes(scaled.contents.streams[name]) == bytes(plain.contents.streams[name])
    assert scaled.error["kg"] == pytest.approx(plain.error["kg"], rel=1e-6)
    decoded, _ = decoder.decode(scaled.contents)
    assert kg(scaled_input, decoded) <= 0.5


def test_coordinates_beyond_what_the_codec_takes_are_refused():
    vertices, faces = CASES["bending grid"]
    huge = vertices * np.float32(1e30)
    huge[3, 40, 1] = 3e30
    with pytest.raises(InputError) as info:
        encoder.encode(huge, faces, Settings())
    assert str(info.value) == (f"input: frame 3, vertex 40: the largest coordinate is {float(np.float32(3e30))!r} "
                               "(axis y), beyond 2^100 (about 1.3e30), the largest magnitude the codec "
                               "takes; rescale the animation")


def test_an_animation_of_only_tiny_coordinates_is_refused():
    vertices, faces = CASES["bending grid"]
    tiny = vertices * np.float32(1e-35)
    with pytest.raises(InputError, match=r"^input: frame \d+, vertex \d+: the largest coordinate is .* below "
                                         r"2\^-100"):
        encoder.encode(tiny, faces, Settings())


def test_a_mesh_collapsed_to_the_origin_still_compresses():
    vertices, faces = CASES["bending grid"]
    result = encoder.encode(np.zeros_like(vertices), faces, Settings())
    decoded, _ = decoder.decode(result.contents)
    assert not decoded.any()
