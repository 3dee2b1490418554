"""Floating point that decides archive bytes, made independent of thread counts.

BLAS and LAPACK split a matrix product or an eigen-decomposition differently with one thread or
with two, so the Gram matrix, its eigenvectors and every projection differ in their last digits
between a laptop (a BLAS thread per core) and a cluster (dask workers run with one). Those digits
reach the bytes: they choose N and q, round coefficients and are stored in the header. So every
step whose floats can reach the archive runs with BLAS on one thread, wherever it runs.

:func:`single_threaded_blas` is a context manager (and a decorator) that may be entered by many
threads of one process at once: BLAS stays on one thread while any of them is inside, and gets
its previous setting back when the last one leaves. (threadpoolctl's own limit is a process-wide
setting saved and restored by each caller, which overlapping threads would undo for each other.)
"""

from __future__ import annotations

import contextlib
import sys
import threading

from threadpoolctl import ThreadpoolController

_lock = threading.Lock()
_depth = 0
#: (library controller, its thread count before the outermost entry) while any thread is inside.
_saved: list = []
_controller = None
#: len(sys.modules) when _controller listed the loaded BLAS libraries.
_modules_seen = -1


def _blas_controller() -> ThreadpoolController:
    """A controller of every BLAS loaded now. A BLAS arrives with an extension module (scipy's
    own OpenBLAS with scipy.linalg), so the libraries are listed again whenever a module was
    imported since the last listing (about 2 ms), not at every entry."""
    global _controller, _modules_seen
    if _controller is None or len(sys.modules) != _modules_seen:
        _controller = ThreadpoolController()
        _modules_seen = len(sys.modules)
    return _controller


def _set_threads(library, count: int) -> None:
    # threadpoolctl (3.6 on) lets only the first Python thread that set an OpenBLAS (pthreads)
    # limit set one again, and ignores every other thread's calls without a word: once the main
    # thread had set a limit (the local pool's, or a guard entered there), a guard entered by a
    # dask worker thread held nothing (a GEMM there ran on two threads). The guard is
    # process-wide by design, so it sets the library's one count itself.
    getattr(library, "_real_set_num_threads", library.set_num_threads)(count)


class _SingleThreadedBlas(contextlib.ContextDecorator):
    def __enter__(self):
        global _depth
        with _lock:
            if _depth == 0:
                libraries = [lib for lib in _blas_controller().lib_controllers if lib.user_api == "blas"]
                _saved[:] = [(lib, lib.get_num_threads()) for lib in libraries]
                for lib in libraries:
                    _set_threads(lib, 1)
            _depth += 1
        return self

    def __exit__(self, *exc):
        global _depth
        with _lock:
            _depth -= 1
            if _depth == 0:
                for lib, count in _saved:
                    _set_threads(lib, count)
                _saved.clear()
        return False


def single_threaded_blas() -> _SingleThreadedBlas:
    """BLAS on one thread inside the block (or the decorated function), for every thread."""
    return _SingleThreadedBlas()
