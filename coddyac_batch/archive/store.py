"""Writing and reading archives (zarr v3 groups on local disk).

The writer fills a hidden temporary sibling directory and renames it into place at the end
(:mod:`coddyac_batch.atomic`), so an interrupted run never leaves an archive that opens as
complete, and a rerun removes what a killed one left. Every array carries a CRC32C
codec; the header attribute carries a CRC32C of its own canonical JSON.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import crc32c
import numpy as np
import zarr
from zarr.codecs import Crc32cCodec

from ..atomic import atomic_directory
from ..remote import filesystem, is_url, sizes
from ..errors import (CorruptArchiveError, FormatError, IncompleteArchiveError, OutputExistsError,
                      UnsupportedVersionError)
from .blob import patch_spans, unpack_blob
from .format import (BASIS_CODECS, FORMAT_VERSION, HEADER_FIELDS, HEADER_FIELDS_V2, HEADER_KEY,
                     PREDICTORS, PROFILES, READABLE_VERSIONS, REQUIRED_STREAMS, STREAM_NAMES)


@dataclass
class ArchiveContents:
    """Everything an archive holds.

    Attributes
    ----------
    header : dict -- the header fields of docs/FORMAT.md (without ``streams`` and ``checksum``,
        which the writer derives)
    streams : dict name -> bytes: the REQUIRED_STREAMS, plus "basis" and "mean" when the basis
        codec is "quantized"
    basis : (3F, N) float64 or float32 array, or None when the basis is a stream
    mean : (3F,) float32 array, or None when there is no mean or it is a stream
    """

    header: dict
    streams: dict
    basis: np.ndarray | None = None
    mean: np.ndarray | None = None
    path: str | None = field(default=None, compare=False)


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def _header_checksum(header: dict) -> str:
    return f"{crc32c.crc32c(_canonical(header)):08x}"


def _array(group, name: str, data: np.ndarray):
    arr = group.create_array(name, shape=data.shape, dtype=data.dtype, chunks=data.shape,
                             compressors=[Crc32cCodec()], filters=None, fill_value=0)
    arr[...] = data
    return arr


def _compact_metadata(root: Path) -> None:
    """Rewrite every zarr.json without indentation: metadata counts in the archive's rate."""
    for meta in root.rglob("zarr.json"):
        doc = json.loads(meta.read_text())
        meta.write_text(json.dumps(doc, separators=(",", ":")))


def write_archive(path, contents: ArchiveContents, overwrite: bool = False) -> Path:
    """Write ``contents`` as an archive directory at ``path``.

    Raises
    ------
    OutputExistsError
        When ``path`` exists and ``overwrite`` is false.
    """
    target = Path(path)
    if target.exists() and not overwrite:
        raise OutputExistsError(f"{target}: output exists (use --overwrite to replace it)")
    with atomic_directory(target, overwrite=overwrite) as tmp:
        group = zarr.open_group(str(tmp), mode="w")
        names = [name for name in STREAM_NAMES if name in contents.streams]
        blob = b"".join(contents.streams[name] for name in names)
        offsets, start = {}, 0
        for name in names:
            offsets[name] = [start, len(contents.streams[name])]
            start += len(contents.streams[name])
        _array(group, "streams", np.frombuffer(blob, dtype=np.uint8))
        if contents.basis is not None:
            _array(group, "basis", np.ascontiguousarray(contents.basis))
        if contents.mean is not None:
            _array(group, "mean", np.ascontiguousarray(contents.mean, dtype=np.float32))
        header = dict(contents.header, format_version=FORMAT_VERSION, streams=offsets)
        group.attrs[HEADER_KEY] = dict(header, checksum=_header_checksum(header))
        _compact_metadata(tmp)
    return target


def _open_group(path, storage_options=None):
    if is_url(path):
        fs, root = filesystem(str(path), storage_options)
        if not fs.exists(root):
            raise FormatError(f"{path}: no such archive")
        if not fs.exists(f"{root}/zarr.json"):
            raise FormatError(f"{path}: not a coddyac archive (no zarr.json)")
    else:
        if not path.exists():
            raise FormatError(f"{path}: no such archive")
        if not (path / "zarr.json").is_file():
            raise FormatError(f"{path}: not a coddyac archive (no zarr.json)")
    try:
        return zarr.open_group(str(path), mode="r", storage_options=storage_options if is_url(path) else None)
    except Exception as exc:  # zarr raises several types for unreadable metadata
        raise CorruptArchiveError(f"{path}/zarr.json: unreadable group metadata ({exc})") from None


def _read_header(path: Path, group) -> dict:
    try:
        raw = group.attrs.get(HEADER_KEY)
    except Exception as exc:
        raise CorruptArchiveError(f"{path}/zarr.json: unreadable attributes ({exc})") from None
    if not isinstance(raw, dict):
        raise FormatError(f"{path}: not a coddyac archive (no '{HEADER_KEY}' attribute)")
    header = dict(raw)
    stored = header.pop("checksum", None)
    version = header.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise FormatError(f"{path}: header field 'format_version' is missing or not an int")
    if version not in READABLE_VERSIONS:
        raise UnsupportedVersionError(
            f"{path}: format version {version} is not supported (this reader knows {list(READABLE_VERSIONS)})")
    if stored != _header_checksum(header):
        raise CorruptArchiveError(f"{path}/zarr.json: header checksum mismatch")
    fields = dict(HEADER_FIELDS, **(HEADER_FIELDS_V2 if version >= 2 else {}))
    for key, kind in fields.items():
        value = header.get(key)
        ok = isinstance(value, kind) or (kind is float and isinstance(value, int))
        if not ok or isinstance(value, bool) and kind is not bool:
            raise FormatError(f"{path}: header field '{key}' is missing or not a {kind.__name__}")
    if header["profile"] not in PROFILES or header["basis_codec"] not in BASIS_CODECS \
            or header["predictor"] not in PREDICTORS:
        raise FormatError(f"{path}: header has an unknown profile, basis_codec or predictor")
    counts = [header[k] for k in ("frames", "vertices", "basis_size")] + \
        ([header["patches"], header["chunk_vertices"]] if version >= 2 else [])
    if min(counts) < 1 or header["basis_size"] > 3 * header["frames"] or header["triangles"] < 0 \
            or not (header["step"] > 0 and header["step"] < float("inf")):
        raise FormatError(f"{path}: header counts or step out of range")
    return header


def _read_array(path: Path, group, name: str) -> np.ndarray:
    try:
        arr = group[name]
    except KeyError:
        raise IncompleteArchiveError(f"{path}: array '{name}' is missing") from None
    except Exception as exc:
        raise CorruptArchiveError(f"{path}/{name}/zarr.json: unreadable array metadata ({exc})") from None
    try:
        if arr.nchunks_initialized != arr.nchunks:
            raise IncompleteArchiveError(f"{path}: array '{name}' has missing chunks")
        return arr[...]
    except IncompleteArchiveError:
        raise
    except Exception as exc:
        raise CorruptArchiveError(f"{path}: array '{name}' is corrupt ({exc})") from None


def _location(path):
    return str(path) if is_url(path) else Path(path)


def read_archive(path, storage_options: dict | None = None) -> ArchiveContents:
    """Read and check an archive (every checksum, every part present); ``path`` may be an fsspec
    URL, opened with ``storage_options``.

    Raises
    ------
    FormatError and its subclasses, naming the part at fault.
    """
    root = _location(path)
    group = _open_group(root, storage_options)
    header = _read_header(root, group)
    blob = _read_array(root, group, "streams")
    if blob.dtype != np.uint8 or blob.ndim != 1:
        raise FormatError(f"{root}: array 'streams' must be 1-D uint8")
    blob = blob.tobytes()
    quantized = header["basis_codec"] == "quantized"
    expected = list(REQUIRED_STREAMS[header["format_version"]]) + (["basis"] + (["mean"] if header["mean"] else []) if quantized else [])
    if sorted(header["streams"]) != sorted(expected):
        raise FormatError(f"{root}: header field 'streams' lists {sorted(header['streams'])}, "
                          f"expected {sorted(expected)}")
    streams = {}
    for name in expected:
        span = header["streams"][name]
        if not (isinstance(span, list) and len(span) == 2 and all(isinstance(v, int) and v >= 0 for v in span)
                and span[0] + span[1] <= len(blob)):
            raise FormatError(f"{root}: header field 'streams.{name}' does not fit the streams array")
        streams[name] = blob[span[0]:span[0] + span[1]]
    basis = mean = None
    frames, n = header["frames"], header["basis_size"]
    if not quantized:
        basis = _read_array(root, group, "basis")
        if basis.shape != (3 * frames, n) or basis.dtype != np.dtype(header["basis_codec"]):
            raise FormatError(f"{root}: array 'basis' has shape {basis.shape} {basis.dtype}, "
                              f"expected ({3 * frames}, {n}) {header['basis_codec']}")
        if header["mean"]:
            mean = _read_array(root, group, "mean")
            if mean.shape != (3 * frames,) or mean.dtype != np.float32:
                raise FormatError(f"{root}: array 'mean' has shape {mean.shape} {mean.dtype}, "
                                  f"expected ({3 * frames},) float32")
    header = {k: v for k, v in header.items() if k != "streams"}
    return ArchiveContents(header=header, streams=streams, basis=basis, mean=mean, path=str(root))


def stored_bits(path, storage_options: dict | None = None, contents: ArchiveContents | None = None) -> dict:
    """Bits on disk of each part: basis, mean, residuals, connectivity, order (including which
    vertices each patch owns and its ghosts) and other (metadata, checksums, patch headers), the
    total, and the number of ghost vertices (what cutting into patches costs)."""
    root = _location(path)
    if is_url(root):
        total = sum(sizes(root, storage_options).values())
    else:
        total = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    group = _open_group(root, storage_options)
    header = _read_header(root, group)

    def chunk_payload(name):
        return int(group[name].nbytes) if name in group else 0

    stream_bytes = {name: header["streams"].get(name, [0, 0])[1] for name in STREAM_NAMES}
    parts = {name: 8 * stream_bytes[name] for name in ("connectivity", "order", "residuals", "basis", "mean")}
    parts["basis"] += 8 * chunk_payload("basis")
    parts["mean"] += 8 * chunk_payload("mean")
    ghosts = 0
    if header["format_version"] >= 2:
        # The caller may already have read (and checked) the archive: do not read it twice.
        contents = contents if contents is not None else read_archive(root, storage_options)
        blob = contents.streams["patches"]
        for offset, length in patch_spans(contents.streams["patch_index"], header["patches"], len(blob), str(root)):
            fields, _ = unpack_blob(blob[offset:offset + length], str(root))
            parts["connectivity"] += 8 * fields["connectivity_bytes"]
            # Which vertices a patch owns, and its ghosts, are vertex-identity information too.
            parts["order"] += 8 * (fields["order_bytes"] + fields["owned_bytes"] + fields["ghost_bytes"])
            parts["residuals"] += 8 * fields["residual_bytes"]
            ghosts += fields["ghosts"]
    parts["other"] = 8 * total - sum(parts.values())
    parts["total"] = 8 * total
    parts["ghost_vertices"] = ghosts
    return parts
