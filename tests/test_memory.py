"""The allocator setting that keeps freed chunk arrays out of the resident set."""

import platform
import subprocess
import sys

import pytest

from coddyac_batch.common import memory

GLIBC = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"

# Chunk-sized arrays allocated and freed by two worker threads, with small blocks kept between
# them, as the encoder's tasks do. Prints how much the resident set grew (MB).
WORKLOAD = r'''
import sys
from concurrent.futures import ThreadPoolExecutor
import numpy as np
from coddyac_batch.common.memory import pin_mmap_threshold
if sys.argv[1] == "pin":
    pin_mmap_threshold()
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20
keep = []
def task(i):
    a = np.ones((600, 4096 + i))
    b = a.astype(np.float32) * 2
    keep.append(np.ones(50 + i))
    return float(b.sum())
base = rss()
with ThreadPoolExecutor(2) as pool:
    list(pool.map(task, range(200)))
print(rss() - base)
'''


def _growth(mode: str) -> float:
    return float(subprocess.run([sys.executable, "-c", WORKLOAD, mode], capture_output=True, text=True,
                                check=True).stdout)


def test_pinning_is_idempotent():
    first = memory.pin_mmap_threshold()
    assert memory.pin_mmap_threshold() == first
    assert first == GLIBC


@pytest.mark.skipif(not GLIBC, reason="the mmap threshold is a glibc setting")
def test_freed_chunk_arrays_leave_the_resident_set():
    # Unpinned, glibc keeps about 60 MB of these freed arrays resident (measured on 2.31+).
    assert _growth("pin") < 20
