"""Keep the resident set honest: large blocks go back to the system when freed.

glibc serves blocks above a threshold with mmap and unmaps them on free, but after the first
such free it raises the threshold (up to 32 MB), so the chunk-sized arrays each task allocates
then come from the heap, where freed memory fragments and stays resident. Measured on a
677k-vertex compress: peak 842 MB by default, 463 MB with the threshold pinned at 1 MiB, same
speed. Pinning it (which also switches the raising off) is what MALLOC_MMAP_THRESHOLD_=1048576
does; dask.distributed workers can be given that environment variable.
"""

from __future__ import annotations

import ctypes
import ctypes.util

#: glibc's mallopt parameter number for the mmap threshold.
_M_MMAP_THRESHOLD = -3
#: Blocks of at least this many bytes are mmapped (and unmapped when freed).
MMAP_THRESHOLD = 1 << 20

_done = False


def pin_mmap_threshold() -> bool:
    """Pin glibc's mmap threshold at MMAP_THRESHOLD (once per process); False where the C
    library is not glibc (nothing to do there)."""
    global _done
    if _done:
        return True
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):
        return False
    if mallopt is None or not mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD):
        return False
    _done = True
    return True
