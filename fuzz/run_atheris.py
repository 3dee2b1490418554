"""Run one fuzz target under atheris (libFuzzer): ``make fuzz`` calls it once per target.

    python -m fuzz.run_atheris TARGET [libFuzzer options] [CORPUS_DIR ...]

e.g. ``python -m fuzz.run_atheris columns -max_total_time=60 -rss_limit_mb=2048 fuzz/corpus/columns``.
TARGET is a name of :data:`fuzz.targets.TARGETS`. The package's Python code is instrumented for
coverage; the numba kernels are left out (atheris rewrites bytecode, which numba would then fail
to compile; their machine code is not instrumented anyway). The memory bound of
:func:`fuzz.targets.memory_bound` is checked unless ``CODDYAC_FUZZ_TRACEMALLOC=0``.
"""

from __future__ import annotations

import os
import sys
import tracemalloc
import warnings
from pathlib import Path

import atheris

PACKAGE = Path(__file__).resolve().parents[1] / "coddyac_batch"


def _kernel_modules() -> list[str]:
    """Module names of the package's numba kernels (the files named ``*_kernels.py``)."""
    root = PACKAGE.parent
    return [".".join(path.relative_to(root).with_suffix("").parts) for path in PACKAGE.rglob("*_kernels.py")]


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1].startswith("-"):
        sys.exit(__doc__)
    name = sys.argv.pop(1)
    with atheris.instrument_imports(include=["coddyac_batch", "fuzz.targets"], exclude=_kernel_modules()):
        from fuzz import targets
    if name not in targets.TARGETS:
        sys.exit(f"unknown target {name!r}; choose from {', '.join(targets.TARGETS)}")
    target = targets.TARGETS[name]
    # Overflow warnings of garbage coefficients are expected, not findings; they only slow it down.
    warnings.simplefilter("ignore")
    # Build the target's contexts and compile every kernel its seeds reach (bounds-checked ones
    # compile afresh) before libFuzzer's clock starts: a first compile takes longer than -timeout.
    from fuzz.corpus import seeds
    for seed in seeds(name):
        target(seed)
    if os.environ.get("CODDYAC_FUZZ_TRACEMALLOC", "1") != "0":
        tracemalloc.start()
    atheris.Setup(sys.argv, target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
