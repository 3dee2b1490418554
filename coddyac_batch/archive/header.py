"""The archive header (the group attribute ``coddyac``, FORMAT.md section 2): its checksum, and
its fields read and checked against its version's layout."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from coddyac_batch.archive.format import (
    BASIS_CODECS,
    HEADER_KEY,
    PREDICTORS,
    PROFILES,
    READABLE_VERSIONS,
    SEGMENT_FIELDS,
    VERTEX_ORDERS,
    header_cells,
    layout,
    segment_header,
)
from coddyac_batch.common.checksum import crc32c
from coddyac_batch.errors import CorruptArchiveError, FormatError, UnsupportedVersionError


@dataclass(frozen=True)
class Segment:
    """Frames ``first .. first + frames - 1`` of the sequence."""

    first: int
    frames: int

    @property
    def stop(self) -> int:
        return self.first + self.frames


def check_layout(segments: list[Segment], n_frames: int) -> str | None:
    """What is wrong with a list of segments read from an archive (None: nothing): they must
    start at frame 0, end at the last frame, each start inside the previous one, after the
    start of the one before that ends (no frame in three segments), and never share all of one."""
    if not segments:
        return "no segments"
    if segments[0].first != 0 or segments[-1].stop != n_frames:
        return f"they cover frames {segments[0].first}..{segments[-1].stop - 1}, not 0..{n_frames - 1}"
    for k, (a, b) in enumerate(zip(segments, segments[1:])):
        if not (a.first < b.first < a.stop < b.stop):
            return (f"segment {k + 1} (frames {b.first}..{b.stop - 1}) does not start inside segment {k} "
                    f"and end after it")
        if k and segments[k - 1].stop > b.first:
            return f"frame {b.first} lies in three segments"
    return None


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def header_checksum(header: dict) -> str:
    """The CRC32C of a header's canonical JSON (its fields but ``checksum``), as 8 hex digits."""
    return f"{crc32c(_canonical(header)):08x}"


def read_header(path: Path, group) -> dict:
    """The header of the archive ``group`` at ``path``, checked: its checksum, and every field
    of its version (:func:`coddyac_batch.archive.format.layout`) with its type and range.

    Raises
    ------
    FormatError and its subclasses, naming the field at fault.
    """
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
    if stored != header_checksum(header):
        raise CorruptArchiveError(f"{path}/zarr.json: header checksum mismatch")
    version_layout = layout(version)
    for key, kind in version_layout.header.items():
        value = header.get(key)
        ok = isinstance(value, kind) or (kind is float and isinstance(value, int))
        if not ok or isinstance(value, bool) and kind is not bool:
            raise FormatError(f"{path}: header field '{key}' is missing or not a {kind.__name__}")
        if kind is float:
            # JSON may spell a number as an integer: integer coefficients times an integer step
            # would stay integers (and overflow), and one beyond every float has no value at all.
            try:
                header[key] = float(value)
            except OverflowError:
                raise FormatError(f"{path}: header field '{key}' is out of range") from None
    target = header.get("target")  # optional: what the compress was asked for (FORMAT.md)
    if target is not None and not (isinstance(target, dict) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in target.values())):
        raise FormatError(f"{path}: header field 'target' is not an object of numbers")
    if header["profile"] not in PROFILES or header["basis_codec"] not in BASIS_CODECS:
        raise FormatError(f"{path}: header has an unknown profile or basis_codec")
    if version_layout.has("segments"):
        _check_segments(path, header)
    else:
        _check_coding(path, header, version)
    if version_layout.has("traversal_order") and header["vertex_order"] not in VERTEX_ORDERS:
        raise FormatError(f"{path}: header field 'vertex_order' is {header['vertex_order']!r}, not one of "
                          f"{list(VERTEX_ORDERS)}")
    if version_layout.has("polygons") and not 1 <= header["polygons"] <= header["triangles"]:
        raise FormatError(f"{path}: header field 'polygons' is {header['polygons']}, not 1 to the "
                          f"{header['triangles']} triangles they are cut into")
    return header


def _check_coding(path, header: dict, version: int, where: str = "header") -> None:
    """The predictor, cells, counts and steps of a header (segmented: of one segment's)."""
    if header["predictor"] not in PREDICTORS:
        raise FormatError(f"{path}: {where} has an unknown predictor")
    if header["predictor"] not in layout(version).predictors:
        raise CorruptArchiveError(f"{path}: predictor {header['predictor']!r} appears from format version 6 on, "
                                  f"this archive is version {version}")
    if layout(version).has("cells"):
        _check_cells(path, header)
    counts = [header[k] for k in ("frames", "vertices", "basis_size")] + \
        [header[k] for k in ("patches", "chunk_vertices") if k in layout(version).header]
    if min(counts) < 1 or header["basis_size"] > 3 * header["frames"] or header["triangles"] < 0 \
            or not all(0 < cell.step < float("inf") for cell in header_cells(header)):
        raise FormatError(f"{path}: {where} counts or step out of range")


def _check_segments(path, header: dict) -> None:
    """A segmented header's 'segments': each entry's fields, each segment's coding as the
    header of its view (:func:`segment_header`), the frames they cover and the totals the header
    states."""
    entries = header["segments"]
    if not entries or not all(isinstance(e, dict) for e in entries):
        raise FormatError(f"{path}: header field 'segments' is not a list of objects")
    for k, entry in enumerate(entries):
        for key, kind in SEGMENT_FIELDS.items():
            value = entry.get(key)
            if not isinstance(value, kind) or isinstance(value, bool):
                raise FormatError(f"{path}: header field 'segments[{k}].{key}' is missing or not a {kind.__name__}")
        # Checked before the segment's header is derived from them (its basis_size is their largest).
        entry["cells"] = _cell_triples(path, entry["cells"], f"segments[{k}].cells")
        view = segment_header(header, k)
        _check_coding(path, view, view["format_version"], f"segment {k}")
        entry["cells"] = view["cells"]
    if header["basis_codec"] != "quantized":
        raise FormatError(f"{path}: a segmented archive codes its bases ('quantized'), not {header['basis_codec']}")
    problem = check_layout([Segment(e["first"], e["frames"]) for e in entries], header["frames"])
    if problem:
        raise FormatError(f"{path}: header field 'segments': {problem}")
    if sum(e["patches"] for e in entries) != header["patches"] or \
            max(c[1] for e in entries for c in e["cells"]) != header["basis_size"]:
        raise FormatError(f"{path}: header field 'segments' covers {sum(e['patches'] for e in entries)} patches, "
                          f"the header says {header['patches']} (or its basis_size is not the largest)")
    if min(header[k] for k in ("frames", "vertices", "patches")) < 1 or header["triangles"] < 0:
        raise FormatError(f"{path}: header counts out of range")


def _cell_triples(path, cells, field: str = "cells") -> list:
    """A header's list of [patches, basis_size, step] triples (counts at least 1), checked, with
    the steps as floats."""
    triples = isinstance(cells, list) and all(
        isinstance(c, list) and len(c) == 3 and all(isinstance(v, int) and not isinstance(v, bool) for v in c[:2])
        and isinstance(c[2], (int, float)) and not isinstance(c[2], bool) for c in cells)
    if not cells or not triples or min(min(c[0], c[1]) for c in cells) < 1:
        raise FormatError(f"{path}: header field '{field}' is not a list of [patches, basis_size, step]")
    try:
        return [[c[0], c[1], float(c[2])] for c in cells]
    except OverflowError:
        raise FormatError(f"{path}: header field '{field}' has a step out of range") from None


def _check_cells(path, header: dict) -> None:
    """A version-7 header's 'cells': [patches, basis_size, step] triples whose runs cover the
    patches, whose largest basis is the header's basis_size, and of which the float codecs (one
    plain basis array) allow one. Steps become floats, as every float field does."""
    cells = header["cells"] = _cell_triples(path, header["cells"])
    if sum(c[0] for c in cells) != header["patches"] or max(c[1] for c in cells) != header["basis_size"]:
        raise FormatError(f"{path}: header field 'cells' covers {sum(c[0] for c in cells)} patches with at most "
                          f"{max(c[1] for c in cells)} basis vectors, the header says {header['patches']} and "
                          f"{header['basis_size']}")
    if header["basis_codec"] != "quantized" and len(cells) != 1:
        raise FormatError(f"{path}: a {header['basis_codec']} basis is one array: it has one cell, "
                          f"not {len(cells)}")
