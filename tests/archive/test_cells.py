"""Format version 7's cells (runs of patches with a basis, a mean and a step of their own): the
header's 'cells' checked on reading, the golden archive with two cells decoded cell by cell, and
the encoder's levels of cells nesting as the rate control assumes."""

from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.api import inspect_archive
from coddyac_batch.archive import read_archive
from coddyac_batch.archive.format import BasisCell, header_cells
from coddyac_batch.codec import decoder
from coddyac_batch.errors import CorruptArchiveError, FormatError
from coddyac_batch.patches import bisection_cells, partition
from coddyac_batch.patches.cells import cell_levels, leaf_count
from coddyac_batch.testing import strategies as s
from tests.archive.header_edit import with_header

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
CELLS = FIXTURES / "v7" / "cells.zarr"


def _with_header(tmp_path, source=CELLS, **fields):
    return with_header(source, tmp_path, **fields)


def test_the_golden_archive_has_two_cells_each_a_patch():
    contents = read_archive(CELLS)
    cells = header_cells(contents.header)
    assert [(c.first_patch, c.patches) for c in cells] == [(0, 1), (1, 1)]
    assert contents.header["basis_size"] == max(c.basis_size for c in cells)
    assert "step" not in contents.header


def test_older_headers_read_as_one_cell_of_every_patch():
    header = read_archive(FIXTURES / "v6" / "subdivided-patches.zarr").header
    assert header_cells(header) == [BasisCell(0, header["patches"], header["basis_size"], header["step"])]
    header = read_archive(FIXTURES / "v1" / "messy-default.zarr").header
    assert header_cells(header) == [BasisCell(0, 1, header["basis_size"], header["step"])]


def test_each_cell_is_rebuilt_from_its_own_basis_and_step():
    contents = read_archive(CELLS)
    quantized, _, vertex_cells = decoder.coefficients(contents)
    bases = decoder.stored_bases(contents)
    cells = header_cells(contents.header)
    vertices, _ = decoder.decode(contents)
    for k, cell in enumerate(cells):
        ids = np.flatnonzero(vertex_cells == k)
        assert len(ids) > 0
        basis, mean = bases[k]
        assert basis.shape[1] == cell.basis_size
        # zeros past the cell's own basis size
        assert not quantized[ids, cell.basis_size:].any()
        want = (basis @ (quantized[ids, :cell.basis_size] * cell.step).T + mean[:, None]).astype(np.float32)
        got = vertices[:, ids].transpose(0, 2, 1).reshape(len(basis), len(ids))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_inspect_lists_every_cell():
    info = inspect_archive(CELLS)
    assert info["step"] is None
    assert [c["patches"] for c in info["cells"]] == [1, 1]


@pytest.mark.parametrize("cells, message", [
    ([], "not a list of"),
    ([[1, 5]], "not a list of"),
    ([[1, 5, "0.1"], [1, 5, 0.1]], "not a list of"),
    ([[0, 5, 0.1], [2, 5, 0.1]], "not a list of"),
    ([[1, True, 0.1], [1, 5, 0.1]], "not a list of"),
    ([[1, 5, 0.1], [2, 5, 0.1]], "covers 3 patches"),
    ([[1, 4, 0.1], [1, 4, 0.1]], "at most 4 basis vectors"),
    ([[1, 5, 0.1], [1, 5, -0.1]], "step out of range"),
    ([[1, 5, 0.1], [1, 5, float("inf")]], "step out of range"),
])
def test_a_malformed_cells_field_is_refused(tmp_path, cells, message):
    root = _with_header(tmp_path, cells=cells)
    with pytest.raises(FormatError, match=message):
        read_archive(root)


def test_a_float_basis_has_one_cell(tmp_path):
    paper = FIXTURES / "v7" / "messy-paper.zarr"
    header = read_archive(paper).header
    n = header["basis_size"]
    with pytest.raises(FormatError, match="one cell"):
        read_archive(_with_header(tmp_path, source=paper, patches=2, cells=[[1, n, 0.01], [1, n, 0.01]]))


def test_a_cell_whose_basis_is_larger_than_the_stored_columns_is_corrupt(tmp_path):
    header = read_archive(CELLS).header
    # Both cells one column larger: the basis stream holds fewer columns than the header says.
    n = header["basis_size"] + 1
    root = _with_header(tmp_path, basis_size=n, cells=[[1, n, c[2]] for c in header["cells"]])
    with pytest.raises(CorruptArchiveError):
        decoder.decode(read_archive(root))


def _mesh(nx=48, ny=24):
    faces, n = s.grid(nx, ny)
    return np.asarray(faces, dtype=np.int64), n


def test_every_level_of_cells_nests_in_the_finest():
    faces, n = _mesh()
    levels = cell_levels(n, faces, 65536, 8)
    assert [level.cells for level in levels] == [1, 2, 4, 8]
    finest = levels[-1].bisection
    for level in levels[1:]:
        assert np.array_equal(level.bisection, finest // (8 // level.cells))
        # the decoder's partition of the level's chunk_vertices has one patch a cell
        assert partition(n, faces, level.chunk_vertices).n_patches == level.cells
        assert np.array_equal(bisection_cells(n, faces, level.chunk_vertices), level.bisection)


def test_leaf_count_bounds():
    assert leaf_count(100_000, 100, 1, False, 16) == 1
    assert leaf_count(300, 100, 1, True, 16) == 1
    assert leaf_count(40_000, 100, 1, True, 16) == 16
    assert leaf_count(40_000, 100, 1, True, 5) == 4
    assert leaf_count(40_000, 100, 1, True, 1) == 1
    # 16 Gram matrices of 3F x 3F float64 past the memory bound: fewer leaves
    assert leaf_count(40_000, 400, 1, True, 16) < 16
    # more patches asked for than the leaves a mesh may have: one basis
    assert leaf_count(40_000, 100, 20, True, 16) == 1
