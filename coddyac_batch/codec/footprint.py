"""What the largest task of a compress needs on a dask worker, estimated before the job starts,
so that a cluster whose workers are too small says so at once, naming the task, instead of
pausing its workers and hanging (a paused worker takes no task, and waits for memory that its
own task holds).

The figures are estimates from measurements on this project's machine (BENCHMARKS.md,
"Millions of vertices"), rounded up: a worker after its first coddyac task holds about 230 MB
(Python, numpy, numba's kernels, dask); a chunk task (the Gram matrix, the projection, pass 3)
about 48 bytes per value it reads and 40 MB besides; a patch's coding about 1 kB per vertex and
24 bytes per coefficient; the cut into standalone patches, where it runs on a worker, 32 bytes
per vertex of the whole mesh (its first frame, the cells and owners) and its face blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

from coddyac_batch.codec.settings import Settings

MB = 1 << 20
#: Resident memory of a worker after its first coddyac task, before the next one.
WORKER_AT_REST = 256 * MB
#: Fixed cost of one task, beyond what scales with its data.
TASK_OVERHEAD = 40 * MB
#: A chunk task, per float32 value it reads (its float64 trajectories, projection and error).
CHUNK_BYTES_PER_VALUE = 48
#: A patch's coding: per vertex (its mesh, traversal and prediction) and per coefficient.
PATCH_BYTES_PER_VERTEX = 1024
PATCH_BYTES_PER_COEFFICIENT = 24
#: Coefficients a vertex is assumed to have at most: more than any shared set needs at KG 0.005
#: (99); the basis may grow to 3F for a motion of high rank, beyond this estimate.
FOOTPRINT_BASIS = 256
#: The cut into standalone patches, per vertex of the mesh, and for its blocks of faces.
CUT_BYTES_PER_VERTEX = 32
CUT_FACE_BLOCKS = 96 * MB


@dataclass(frozen=True)
class Footprint:
    """The memory one worker needs for the job's largest task: ``what`` names the task (its
    size), ``task_bytes`` is what the task itself needs, ``bytes`` that plus a worker at rest."""

    what: str
    task_bytes: int

    @property
    def bytes(self) -> int:
        return WORKER_AT_REST + self.task_bytes


def largest_task(settings: Settings, n_vertices: int, n_frames: int, cut_on_worker: bool) -> Footprint:
    """The largest task of compressing ``n_vertices`` x ``n_frames`` with ``settings``
    (``cut_on_worker``: the mesh is cut into standalone patches by a task)."""
    frames = min(n_frames, settings.segment_frames)
    chunk = min(n_vertices, settings.read_vertices)
    patch = min(n_vertices, settings.patch_vertices)
    basis = min(3 * frames, settings.basis_size or FOOTPRINT_BASIS)
    tasks = [
        Footprint(f"a chunk of {chunk:,} vertices x {frames} frames",
                  TASK_OVERHEAD + CHUNK_BYTES_PER_VALUE * 3 * frames * chunk),
        Footprint(f"a patch of {patch:,} vertices (up to {basis} coefficients each)",
                  TASK_OVERHEAD + patch * (PATCH_BYTES_PER_VERTEX + PATCH_BYTES_PER_COEFFICIENT * basis)),
    ]
    if cut_on_worker:
        tasks.append(Footprint(f"the cut of the mesh's {n_vertices:,} vertices into patches",
                               TASK_OVERHEAD + CUT_FACE_BLOCKS + CUT_BYTES_PER_VERTEX * n_vertices))
    return max(tasks, key=lambda task: task.task_bytes)
