"""Bases per region (format version 7's cells) on real and generated motion: kept where they
code smaller, each cell decoded with its own basis to within the target, and the choice made from
the connectivity and the Gram matrices alone (the same on every scheduler)."""

import numpy as np
import pytest

from coddyac_batch import metrics
from coddyac_batch.archive.format import header_cells
from coddyac_batch.codec import decoder, encoder
from coddyac_batch.codec.settings import Settings
from tests.fixtures.regenerate import _two_motions_mesh
from tests.shared_data import load_dataset


def _archive_bytes(contents) -> int:
    return sum(len(s) for s in contents.streams.values()) + sum(len(b) for b in contents.patches)


@pytest.mark.parametrize("name", ["dance", "horse_gallop"])
def test_regions_with_bases_of_their_own_code_smaller_within_the_target(name):
    vertices, faces = load_dataset(name)
    cells = encoder.encode(vertices, faces, Settings(target_kg=0.3))
    one = encoder.encode(vertices, faces, Settings(target_kg=0.3, max_cells=1))
    assert len(header_cells(cells.contents.header)) > 1
    assert len(header_cells(one.contents.header)) == 1
    assert _archive_bytes(cells.contents) < 0.85 * _archive_bytes(one.contents)
    decoded, _ = decoder.decode(cells.contents)
    assert metrics.kg_error(vertices, decoded) <= 0.3
    assert metrics.kg_error(vertices, decoded) == pytest.approx(cells.error["kg"], rel=1e-4)


def test_a_mesh_whose_halves_move_apart_gets_a_basis_per_half():
    vertices, faces = _two_motions_mesh()
    result = encoder.encode(vertices, faces, Settings(target_kg=0.3))
    cells = header_cells(result.contents.header)
    assert [c.patches for c in cells] == [1, 1]
    # each half has its own three modes and the shape: fewer vectors than the 8 of one basis
    one = header_cells(encoder.encode(vertices, faces, Settings(target_kg=0.3, max_cells=1)).contents.header)
    assert max(c.basis_size for c in cells) < one[0].basis_size


def test_the_paper_profile_keeps_one_basis():
    vertices, faces = _two_motions_mesh()
    result = encoder.encode(vertices, faces, Settings(profile="paper", target_kg=0.3))
    assert len(header_cells(result.contents.header)) == 1


def test_a_fixed_basis_size_and_step_apply_to_every_cell():
    vertices, faces = _two_motions_mesh()
    result = encoder.encode(vertices, faces, Settings(basis_size=4, step=0.004))
    assert {(c.basis_size, c.step) for c in header_cells(result.contents.header)} == {(4, 0.004)}
    decoded, _ = decoder.decode(result.contents)
    assert metrics.kg_error(vertices, decoded) == pytest.approx(result.error["kg"], rel=1e-4)


def test_the_same_input_gives_the_same_cells_and_bytes():
    vertices, faces = _two_motions_mesh()
    first = encoder.encode(vertices, faces, Settings(target_kg=0.3, read_vertices=100))
    again = encoder.encode(np.ascontiguousarray(vertices), faces.copy(), Settings(target_kg=0.3, read_vertices=100))
    assert first.contents.header == again.contents.header
    assert first.contents.streams == again.contents.streams and first.contents.patches == again.contents.patches
