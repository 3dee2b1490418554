"""Where dask runs the library's per-chunk steps: a local pool, or a dask.distributed cluster.

``map_fn(function, items)`` is the one hook the library's encoder and decoder take; here it
becomes one dask task per item, gathered in item order (so results, and the archive's bytes, do
not depend on the scheduler or on the order tasks finish in).
"""

from __future__ import annotations

import contextlib
import os

import dask

ADDRESS_VARIABLE = "DASK_SCHEDULER_ADDRESS"


def _mapper(scheduler, **options):
    def map_fn(function, items):
        tasks = [dask.delayed(function, pure=False)(item) for item in items]
        return list(dask.compute(*tasks, scheduler=scheduler, **options))
    return map_fn


@contextlib.contextmanager
def dask_map(address: str | None = None, workers: int | None = None):
    """Yield a ``map_fn`` running on the cluster at ``address`` (or DASK_SCHEDULER_ADDRESS),
    else on a local thread pool of ``workers`` threads (default: every core)."""
    address = address or os.environ.get(ADDRESS_VARIABLE) or None
    if address:
        from distributed import Client
        with Client(address, set_as_default=False) as client:
            yield _mapper(client)
        return
    yield _mapper("threads", num_workers=workers or os.cpu_count() or 1)
