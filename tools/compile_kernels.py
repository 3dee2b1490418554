"""Compile the decoder's numba kernels ahead of time into ``coddyac_batch.common._compiled_kernels``
(run by ``make install``; see ``coddyac_batch/common/kernels.py`` for why and how calls find them).

The signatures are the ones the decoder really calls with: the golden archives of every
version are decoded with numba (``CODDYAC_JIT_KERNELS=1``) to every frame output, by frame
ranges and through ``open_archive``, and so is a generated mesh large enough for the paths of
large meshes; each kernel's compiled signatures are then read back from its dispatcher. A
signature this misses still works (its calls go to numba); one it finds that has a type the
compiled module cannot take (a tuple, a record) is left to numba too.

Usage: python -m tools.compile_kernels [--fixtures DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import warnings
from pathlib import Path

from coddyac_batch.common import kernels

#: The oldest version whose archives are decoded to find signatures (older ones decode with
#: the same kernels or with numba).
FIRST_VERSION = 7


def decode_everything(fixtures: Path, scratch: Path) -> int:
    """Decode every golden archive from version FIRST_VERSION on in every way the decoder can;
    returns how many archives."""
    from coddyac_batch import open_archive
    from pipelines.cli import main

    archives = sorted(p for p in fixtures.glob("v*/*.zarr") if int(p.parent.name[1:]) >= FIRST_VERSION)
    for archive in archives:
        for output in ("a.npz", "a.pc2", "a.zarr"):
            _run(main, ["decompress", str(archive), str(scratch / output), "--overwrite", "--quiet"])
        opened = open_archive(archive)
        start = len(opened) // 2
        _run(main, ["decompress", str(archive), str(scratch / "b.npz"), "--overwrite", "--quiet",
                    "--frames", f"{start}:{min(len(opened), start + 2)}"])
        opened.frames(0, len(opened))
    return len(archives)


#: Vertices of the generated mesh whose decoding takes the paths only large meshes take (the
#: partition's first cut bisected on two threads from 65 536 vertices).
LARGE_VERTICES = 70_000


def decode_large(scratch: Path) -> None:
    """Compress a generated grid of LARGE_VERTICES vertices (3 frames) and decode it."""
    import numpy as np

    from coddyac_batch.testing.strategies import grid
    from pipelines.cli import main

    side = int(LARGE_VERTICES ** 0.5)
    faces, n = grid(side, side)
    i, j = np.divmod(np.arange(n), side + 1)
    rest = np.stack([i, j, np.zeros(n)], axis=1) / side
    frames = np.stack([rest + 0.01 * k * np.sin(3 * rest[:, ::-1]) for k in range(3)]).astype(np.float32)
    source, archive = scratch / "large.npz", scratch / "large.zarr"
    np.savez(source, vertices=frames, faces=np.asarray(faces, dtype=np.int64))
    _run(main, ["compress", str(source), str(archive), "--quiet"])
    _run(main, ["decompress", str(archive), str(scratch / "large-out.npz"), "--overwrite", "--quiet"])


def _run(main, argv: list[str]) -> None:
    try:
        main(argv)
    except SystemExit as stop:
        if stop.code:
            raise RuntimeError(f"coddyac {' '.join(argv)} exited with {stop.code}") from None


def argument_key(numba_type):
    """:func:`coddyac_batch.common.kernels.argument_key` of a value numba typed as
    ``numba_type``; None for types the compiled module does not take."""
    from numba.core import types
    from numba.np.numpy_support import as_dtype

    if isinstance(numba_type, types.Array):
        if not numba_type.aligned:
            return None  # numba types every array it is given as aligned
        return [as_dtype(numba_type.dtype).str, numba_type.ndim, numba_type.layout, numba_type.mutable]
    if isinstance(numba_type, (types.Boolean, types.Integer, types.Float)):
        return as_dtype(numba_type).str
    return None


def called_kernels():
    """(module, name, dispatcher, signature, argument keys) of every kernel the decoding ran
    whose arguments the compiled module can take."""
    from numba.core.registry import CPUDispatcher

    sources = {p.resolve() for p in kernels.kernel_sources()}
    found = []
    for module_name, module in sorted(sys.modules.items()):
        if not module_name.startswith("coddyac_batch.") or getattr(module, "__file__", None) is None:
            continue
        if Path(module.__file__).resolve() not in sources:
            continue
        for name, value in sorted(vars(module).items()):
            if not isinstance(value, CPUDispatcher) or value.py_func.__module__ != module_name:
                continue
            for signature in value.signatures:
                keys = [argument_key(t) for t in signature]
                if all(k is not None for k in keys):
                    found.append((module_name, name, value, signature, keys))
    return found


#: The numba options a compiled twin reproduces. A kernel with any other (fastmath: its sums
#: would follow the compile target's vector width) stays with numba.
COMPILED_OPTIONS = {"nopython", "cache", "nogil", "boundscheck"}


def compile_module(found, out_dir: Path) -> list[dict]:
    """Build the extension module and move it into ``out_dir`` (a rename: a process that has
    the old one loaded keeps it intact); returns the table's entries."""
    from numba.core import typing
    from numba.pycc import CC
    from numba.pycc import compiler as pycc_compiler

    nogil, entries = {}, []
    cc = CC(kernels.COMPILED_MODULE.rsplit(".", 1)[1])
    cc.verbose = False
    for module_name, name, dispatcher, signature, keys in found:
        options = dispatcher.targetoptions
        if set(options) - COMPILED_OPTIONS:
            continue
        symbol = f"k{len(entries)}_{name.lstrip('_')}"
        return_type = dispatcher.overloads[signature].signature.return_type
        cc.export(symbol, typing.signature(return_type, *signature))(dispatcher.py_func)
        nogil[dispatcher.py_func] = bool(options.get("nogil", False))
        entries.append({"module": module_name, "kernel": name, "symbol": symbol, "arguments": keys})

    # pycc compiles every export with one set of flags; give each kernel its own nogil (the
    # threads of the decoder run kernels side by side only when they release the GIL).
    plain_compile = pycc_compiler.compile_extra

    def compile_with_kernel_flags(typingctx, targetctx, func, args, return_type, flags, *rest, **kw):
        flags = flags.copy()
        flags.release_gil = nogil.get(func, False)
        return plain_compile(typingctx, targetctx, func, args, return_type, flags, *rest, **kw)

    pycc_compiler.compile_extra = compile_with_kernel_flags
    try:
        with tempfile.TemporaryDirectory() as build, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numba.pycc's own deprecation notice
            cc.output_dir = build
            cc.compile()
            built = Path(build) / cc.output_file
            os.replace(built, out_dir / built.name)
    finally:
        pycc_compiler.compile_extra = plain_compile
    return entries


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    root = Path(__file__).resolve().parents[1]
    parser.add_argument("--fixtures", type=Path, default=root / "tests" / "fixtures")
    args = parser.parse_args(argv)
    os.environ[kernels.JIT_ONLY_VARIABLE] = "1"  # every call through numba, which records its signatures
    with tempfile.TemporaryDirectory() as scratch, contextlib.redirect_stdout(io.StringIO()):
        count = decode_everything(args.fixtures, Path(scratch))
        decode_large(Path(scratch))
    found = called_kernels()
    table_file = kernels.TABLE_FILE
    table_file.unlink(missing_ok=True)  # a half-built module is never taken for a built one
    try:
        entries, unavailable = compile_module(found, table_file.parent), None
    except (ImportError, OSError, RuntimeError) as error:  # no numba.pycc (a later numba), no C compiler
        entries, unavailable = [], f"{type(error).__name__}: {error}"
        print(f"kernels not compiled ahead of time ({unavailable}): every call goes to numba")
    table = {"sources": kernels.sources_digest(), "kernels": entries, "unavailable": unavailable}
    partial = table_file.with_suffix(".partial")
    partial.write_text(json.dumps(table, indent=1) + "\n")
    partial.replace(table_file)
    if entries:
        print(f"compiled {len(entries)} kernel signatures ahead of time (from {count} archives)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
