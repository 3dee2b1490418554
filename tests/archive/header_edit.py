"""Copies of golden archives with header fields changed (and the header checksum made right
again), for the tests of what the reader refuses."""

import json
import shutil
from pathlib import Path

from coddyac_batch.archive.format import HEADER_KEY
from coddyac_batch.archive.header import header_checksum


def with_header(source: Path, tmp_path: Path, **fields) -> Path:
    """A copy of the archive ``source`` in ``tmp_path`` whose header has ``fields`` set."""
    root = tmp_path / "a.zarr"
    shutil.copytree(source, root)
    meta = json.loads((root / "zarr.json").read_text())
    header = dict(meta["attributes"][HEADER_KEY])
    header.pop("checksum")
    header.update(fields)
    header["checksum"] = header_checksum(header)
    meta["attributes"][HEADER_KEY] = header
    (root / "zarr.json").write_text(json.dumps(meta))
    return root
