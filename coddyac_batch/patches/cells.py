"""Which patches may share a basis (format version 7's cells), as the encoder weighs them.

Parts of a mesh that move differently (limbs, a head, a tail) need fewer basis vectors each than
the whole mesh needs for all of them: a basis per region codes the same error in fewer bits.
The regions come from the bisection that cuts the patches (:mod:`.partition`): cutting a mesh
into ``K = 2^j`` patches halves every set at each split, so the ``2^j`` patches of one level are
unions of consecutive patches of every finer power-of-two level. Pass 1 therefore sums a Gram
matrix per *leaf* (a cell of the finest level) and any coarser level's cell is a run of leaves:
every level is weighed from one pass over the input.

A level of K > 1 cells cuts the mesh into exactly K patches, one a cell; level 1 is the one
basis of every earlier version, over the patches of the user's ``patch_vertices``. Levels past 1
are offered only where every patch is in the rate sample (the rate of each cell is measured on
its own patches) and its Gram matrices fit :data:`GRAM_LEAVES_BYTES`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coddyac_batch.patches.partition import bisection_cells

#: Fewest vertices a cell of a level may average: below, its basis costs more than it saves.
MIN_CELL_VERTICES = 256
#: Bytes of the leaves' Gram matrices (3F x 3F float64 each) one pass-1 task may hold.
GRAM_LEAVES_BYTES = 48 << 20


@dataclass(frozen=True)
class CellLevel:
    """One way of giving the patches bases: ``cells`` bases over the partition of at most
    ``chunk_vertices`` a patch (the header's chunk_vertices), whose bisection cell of every
    vertex is ``bisection`` (V,) int32."""

    cells: int
    chunk_vertices: int
    bisection: np.ndarray


def leaf_count(n_vertices: int, frames: int, base_patches: int, every_patch_sampled: bool, max_cells: int) -> int:
    """Cells of the finest level weighed (1: one basis only): a power of two, at most
    ``max_cells`` (``Settings.max_cells``), with MIN_CELL_VERTICES a cell, their Gram matrices
    within GRAM_LEAVES_BYTES, and at least the patches the user's patch size asks for."""
    if not every_patch_sampled:
        return 1
    gram_bytes = 8 * (3 * frames) ** 2
    leaves = 1
    while 2 * leaves <= max_cells and n_vertices >= 2 * leaves * MIN_CELL_VERTICES \
            and 2 * leaves * gram_bytes <= GRAM_LEAVES_BYTES:
        leaves *= 2
    return leaves if leaves >= max(2, base_patches) else 1


def cell_levels(n_vertices: int, faces: np.ndarray, patch_vertices: int, leaves: int) -> list[CellLevel]:
    """Level 1 (the user's patches, one basis) and every level of 2 .. ``leaves`` cells
    (powers of two) whose bisection nests in the leaves' (it does, by construction; a level
    that did not would be weighed on the wrong Gram matrices, so it is left out)."""
    base = CellLevel(1, patch_vertices, bisection_cells(n_vertices, faces, patch_vertices))
    if leaves == 1:
        return [base]
    finest = bisection_cells(n_vertices, faces, -(-n_vertices // leaves))
    levels = [base]
    k = 2
    while k <= leaves:
        chunk = -(-n_vertices // k)
        cells = finest if k == leaves else bisection_cells(n_vertices, faces, chunk)
        if -(-n_vertices // chunk) == k and np.array_equal(cells, finest // (leaves // k)):
            levels.append(CellLevel(k, chunk, cells))
        k *= 2
    return levels
