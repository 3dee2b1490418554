"""What the USD reader and writer share: the suffixes and defaults, opening a stage, and USD's
errors turned into one-line messages.
"""

from __future__ import annotations

import contextlib
import os
import re
import zipfile

from coddyac_batch.common.validate import one_line
from coddyac_batch.errors import InputError

#: The suffixes of USD files, read and written.
USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
#: Bytes of frames a :class:`USDSource` keeps for the reads ahead (see the module documentation).
DEFAULT_CACHE_BYTES = 128 << 20
#: Bytes of points a :class:`USDSink` takes between two saves of its crate file.
DEFAULT_SAVE_BYTES = 64 << 20
#: The time codes per second of an output told nothing about its timing (USD's own default).
DEFAULT_TIME_CODES_PER_SECOND = 24.0
#: The prim path of an output's mesh when the metadata names none.
DEFAULT_PRIM = "/Mesh"
#: Bytes of frames got from one opening of a crate file, which USD maps into memory: the pages a
#: Get touched count as resident until the stage is closed, so a long read opens the file again
#: (an opening costs about a millisecond).
MAPPED_BYTES = 32 << 20
#: Paths named at most in a message listing meshes.
_LISTED = 8
# The text of one error in a Tf.ErrorException: "Error in 'FUNCTION' at line N in file F : 'TEXT'".
_TF_ERROR = re.compile(r"in file \S+ : '(.*?)'(?=\s*(?:Error in|$))", re.DOTALL)
_PXR_NAMESPACE = re.compile(r"pxrInternal_\w+?__pxrReserved__::")
_CRATE_MAGIC = b"PXR-USDC"


def usd_message(exc: BaseException) -> str:
    """The first (root-cause) error of a Tf.ErrorException on one line, without USD's source
    locations and namespaces."""
    text = str(exc)
    found = _TF_ERROR.findall(text)
    return one_line(_PXR_NAMESPACE.sub("", found[0] if found else text)) or type(exc).__name__


@contextlib.contextmanager
def usd_errors(where: str):
    """Turn USD's errors (a corrupt value deep in a crate file, say) into a one-line InputError
    naming ``where``."""
    from pxr import Tf

    try:
        yield
    except Tf.ErrorException as exc:
        raise InputError(f"{where}: corrupt or unreadable USD data: {usd_message(exc)}") from None


def listing(paths: list[str]) -> str:
    shown = ", ".join(paths[:_LISTED])
    return shown if len(paths) <= _LISTED else f"{shown} and {len(paths) - _LISTED} more"


def open_stage(name: str):
    """The stage of a USD file, or a one-line InputError naming the file."""
    from pxr import Tf, Usd

    if not os.path.exists(name):
        raise InputError(f"{name}: no such file")
    if os.path.isdir(name):
        raise InputError(f"{name}: is a directory, not a USD file")
    try:
        stage = Usd.Stage.Open(name, Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise InputError(f"{name}: not a readable USD file: {usd_message(exc)}") from None
    if stage is None:
        raise InputError(f"{name}: not a readable USD file")
    return stage


def is_crate(name: str) -> bool:
    """Whether a USD file's root layer is binary (crate), which USD maps into memory: a
    ``.usdc`` (or ``.usd``) starting with the crate signature, or a ``.usdz`` package whose first
    file (its root layer) is a ``.usdc``."""
    try:
        with open(name, "rb") as fh:
            head = fh.read(len(_CRATE_MAGIC))
        if head.startswith(b"PK"):
            with zipfile.ZipFile(name) as package:
                names = package.namelist()
            return bool(names) and names[0].lower().endswith(".usdc")
    except (OSError, zipfile.BadZipFile):
        return False  # USD opened it: keep the stage rather than guess again
    return head == _CRATE_MAGIC


def is_prim_path(text: str) -> bool:
    """Whether ``text`` is an absolute prim path (``/Root/Mesh``)."""
    from pxr import Sdf

    return bool(Sdf.Path.IsValidPathString(text)[0]) and Sdf.Path(text).IsAbsolutePath() \
        and Sdf.Path(text).IsPrimPath()
