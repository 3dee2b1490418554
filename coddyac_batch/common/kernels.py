"""The numba kernels as the wrappers call them: compiled ahead of time where ``make install``
built them (``tools/compile_kernels.py``), just in time otherwise.

Why: a process that decodes a few frames spends more on numba than on the frames. Importing
numba costs about 0.2 s, and its first call of a cached kernel about 0.4 s more (it loads every
typing registry, and those import scipy.linalg), while the frames of a seek take 0.2 s. The
kernels the decoder calls are therefore also compiled into an extension module
(``_compiled_kernels``), with the signatures the decoder calls them with, which imports in a
millisecond and never imports numba.

A call goes to the compiled function only when its arguments have exactly the types that
function was compiled for (an array's dtype, dimensions, layout and writeability, a scalar's
type: what numba's own dispatch keys on), and when the compiled module was built from
the kernel sources as they are now (a hash of them is stored beside it). Anything else goes to
the numba dispatcher, which is imported then. Both run the same code through the same compiler,
without fastmath, so they give the same bits; ``CODDYAC_JIT_KERNELS=1`` sends every call to
numba (the tests compare the two).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import threading
from pathlib import Path

import numpy as np

#: The package's root, the compiled module's name and the table of what it holds.
PACKAGE_ROOT = Path(__file__).resolve().parents[1]
COMPILED_MODULE = "coddyac_batch.common._compiled_kernels"
TABLE_FILE = Path(__file__).with_name("_compiled_kernels.json")
JIT_ONLY_VARIABLE = "CODDYAC_JIT_KERNELS"


def kernel_sources() -> list[Path]:
    """Every file a kernel's code comes from: the private kernel modules and their constants
    (``_*kernels*.py``, ``_*constants.py``: kernels import nothing else of the package)."""
    found = [p for p in PACKAGE_ROOT.rglob("_*.py")
             if "kernels" in p.stem or p.stem.endswith("_constants")]
    return sorted(found, key=lambda p: p.relative_to(PACKAGE_ROOT).as_posix())


def sources_digest() -> str:
    """sha256 over the kernel sources' paths and bytes: the compiled module is used only when
    it was built from exactly these."""
    digest = hashlib.sha256()
    for path in kernel_sources():
        digest.update(path.relative_to(PACKAGE_ROOT).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def argument_key(value):
    """What numba's dispatch tells ``value``'s type by, as a hashable key; None for a type that
    no compiled function takes."""
    if isinstance(value, np.ndarray):
        flags = value.flags
        layout = "C" if flags.c_contiguous else "F" if flags.f_contiguous else "A"
        return (value.dtype.str, value.ndim, layout, bool(flags.writeable))
    if isinstance(value, (bool, np.bool_)):
        return "|b1"
    if isinstance(value, int):
        return "<i8" if -(2**63) <= value < 2**63 else None
    if isinstance(value, float):
        return "<f8"
    if isinstance(value, np.generic):
        return value.dtype.str
    return None


_compiled: dict[tuple[str, str], dict[tuple, object]] | None = None
_load_lock = threading.Lock()


def _load_compiled() -> dict[tuple[str, str], dict[tuple, object]]:
    """(module, kernel) -> {argument keys: compiled function}; empty where there is no
    compiled module, it is stale, or the environment asks for numba."""
    if os.environ.get(JIT_ONLY_VARIABLE, "") not in ("", "0"):
        return {}
    try:
        table = json.loads(TABLE_FILE.read_text())
        if table.get("sources") != sources_digest():
            return {}
        module = importlib.import_module(COMPILED_MODULE)
    except (OSError, ValueError, ImportError):
        return {}
    functions: dict[tuple[str, str], dict[tuple, object]] = {}
    for entry in table["kernels"]:
        key = tuple(tuple(a) if isinstance(a, list) else a for a in entry["arguments"])
        functions.setdefault((entry["module"], entry["kernel"]), {})[key] = getattr(
            module, entry["symbol"])
    return functions


def compiled_functions() -> dict[tuple[str, str], dict[tuple, object]]:
    """The compiled module's functions, loaded once a process."""
    global _compiled
    if _compiled is None:
        with _load_lock:
            if _compiled is None:
                _compiled = _load_compiled()
    return _compiled


class Kernel:
    """A numba kernel called through its compiled twin where one matches the arguments."""

    __slots__ = ("module", "name", "_variants", "_dispatcher")

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name
        self._variants = None
        self._dispatcher = None

    def __repr__(self) -> str:
        return f"Kernel({self.module}.{self.name})"

    def dispatcher(self):
        """The numba dispatcher (imports the kernel module, and numba, on first use)."""
        if self._dispatcher is None:
            self._dispatcher = getattr(importlib.import_module(self.module), self.name)
        return self._dispatcher

    def compiled_for(self, args) -> object | None:
        """The compiled function for exactly these arguments' types, or None."""
        if self._variants is None:
            self._variants = compiled_functions().get((self.module, self.name), {})
        if not self._variants:
            return None
        key = tuple(argument_key(a) for a in args)
        return self._variants.get(key)

    def __call__(self, *args):
        function = self.compiled_for(args)
        if function is None:
            function = self.dispatcher()
        return function(*args)


class Kernels:
    """A kernel module's kernels by attribute, each a :class:`Kernel` (the module itself, and
    numba, are imported only when a call has no compiled twin)."""

    def __init__(self, module: str):
        self._module = module
        self._kernels: dict[str, Kernel] = {}

    def __getattr__(self, name: str) -> Kernel:
        if name.startswith("__") or name.isupper():  # constants live in the _constants modules
            raise AttributeError(f"{self._module} has no kernel {name!r}")
        found = self._kernels.get(name)
        if found is None:
            found = self._kernels[name] = Kernel(self._module, name)
        return found
