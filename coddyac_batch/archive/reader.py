"""Reading archives (zarr v3 groups, on local disk or at an fsspec URL): every checksum checked,
every part present, and what each part costs on the storage (:func:`stored_bits`).

Every read goes through :func:`~coddyac_batch.storage.remote.storage_call`: a failure of the
storage is retried, then raised as StorageError; any other failure of a read means bad bytes
(CorruptArchiveError) and a missing part stays IncompleteArchiveError.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from coddyac_batch.archive.blob import BLOB_HEADER_MAX, blob_fields, patch_lengths, patch_spans, unpack_blob
from coddyac_batch.archive.chunks import ArchivePatches, chunk_bytes, chunk_keys, corruption
from coddyac_batch.archive.contents import ArchiveContents
from coddyac_batch.archive.description import read_description
from coddyac_batch.archive.format import STREAM_NAMES, layout, layout_of, segment_stream
from coddyac_batch.archive.header import read_header
from coddyac_batch.archive.local import CRC_BYTES, open_local_group
from coddyac_batch.errors import CorruptArchiveError, FormatError, IncompleteArchiveError
from coddyac_batch.storage.remote import exists, is_url, sizes, storage_call, url_options


def _open_group(path, storage_options=None):
    if not exists(path, storage_options):
        raise FormatError(f"{path}: no such archive")
    metadata = f"{path}/zarr.json"
    if not (exists(metadata, storage_options) if is_url(path) else
            storage_call((path / "zarr.json").is_file, metadata, "looking it up")):
        raise FormatError(f"{path}: not a coddyac archive (no zarr.json)")
    if not is_url(path):
        # A local archive of the writer's layout is read as files (no zarr import: issue 26).
        local = storage_call(functools.partial(open_local_group, path), metadata, "zarr.json")
        if local is not None:
            return local
    import zarr

    # zarr raises several types for unreadable metadata: all of them mean bad bytes.
    return storage_call(functools.partial(zarr.open_group, str(path), mode="r",
                                          storage_options=url_options(path, storage_options)),
                        path, "zarr.json", corruption(f"{metadata}: unreadable group metadata"))


def _member(path, group, name: str):
    """The array ``name`` of an archive's group, its metadata read."""
    def unreadable(exc):
        if isinstance(exc, KeyError):
            return IncompleteArchiveError(f"{path}: array '{name}' is missing")
        return CorruptArchiveError(f"{path}/{name}/zarr.json: unreadable array metadata ({exc})")

    return storage_call(lambda: group[name], path, f"array '{name}'", unreadable)


def _read_array(path: Path, group, name: str, storage_options: dict | None = None) -> np.ndarray:
    arr = _member(path, group, name)
    corrupt = corruption(f"{path}: array '{name}' is corrupt")
    if storage_call(lambda: arr.nchunks_initialized, path, f"array '{name}'", corrupt) != arr.nchunks:
        raise IncompleteArchiveError(f"{path}: array '{name}' has missing chunks")
    # No checksum covers the shape zarr.json declares: before anything that size is allocated, it
    # must be what the one stored chunk holds (its bytes, then 4 of crc32c).
    stored = chunk_bytes(path, name, f"{name}/c/" + "/".join(["0"] * arr.ndim), storage_options)
    if tuple(arr.chunks) != tuple(arr.shape) or stored != arr.nbytes + CRC_BYTES:
        raise CorruptArchiveError(f"{path}: array '{name}' declares shape {arr.shape} {arr.dtype} "
                                  f"({arr.nbytes} bytes), but its chunk holds {stored - CRC_BYTES}")
    return storage_call(lambda: arr[...], path, f"array '{name}'", corrupt)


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
    header = read_header(root, group)
    blob = _read_array(root, group, "streams", storage_options)
    if blob.dtype != np.uint8 or blob.ndim != 1:
        raise FormatError(f"{root}: array 'streams' must be 1-D uint8")
    blob = blob.tobytes()
    quantized = header["basis_codec"] == "quantized"
    archive_layout = layout_of(header)
    expected = list(archive_layout.streams) + (basis_streams(header) if quantized else [])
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
        basis = _read_array(root, group, "basis", storage_options)
        if basis.shape != (3 * frames, n) or basis.dtype != np.dtype(header["basis_codec"]):
            raise FormatError(f"{root}: array 'basis' has shape {basis.shape} {basis.dtype}, "
                              f"expected ({3 * frames}, {n}) {header['basis_codec']}")
        if header["mean"]:
            mean = _read_array(root, group, "mean", storage_options)
            if mean.shape != (3 * frames,) or mean.dtype != np.float32:
                raise FormatError(f"{root}: array 'mean' has shape {mean.shape} {mean.dtype}, "
                                  f"expected ({3 * frames},) float32")
    patches = _patches(root, group, header, streams, storage_options) if archive_layout.has("patch_rows") else None
    header = {k: v for k, v in header.items() if k != "streams"}
    return ArchiveContents(header=header, streams=streams, basis=basis, mean=mean, path=str(root),
                           patches=patches, description=read_description(root, group))


def basis_streams(header: dict) -> list[str]:
    """The names of the streams holding a quantized basis and mean: 'basis' and 'mean', or in
    a segmented archive each segment's ('basis.0', 'mean.0', 'basis.1', ...)."""
    names = ["basis"] + (["mean"] if header["mean"] else [])
    if not layout_of(header).has("segments"):
        return names
    return [segment_stream(name, k) for k in range(len(header["segments"])) for name in names]


def _patches(root, group, header: dict, streams: dict, storage_options) -> ArchivePatches:
    """The 'patches' array, checked: its shape and codecs' layout, and every chunk
    that the patch index says holds bytes present (the CRC of each is checked when read)."""
    lengths = patch_lengths(streams["patch_index"], header["patches"], str(root))
    arr = _member(root, group, "patches")
    if arr.dtype != np.uint8 or arr.ndim != 2 or arr.shape[0] != header["patches"] \
            or arr.chunks[0] != 1 or max(lengths, default=0) > arr.shape[1]:
        raise FormatError(f"{root}: array 'patches' has shape {arr.shape} {arr.dtype} and chunks {arr.chunks}, "
                          f"which do not hold {header['patches']} patches of up to {max(lengths, default=0)} bytes")
    chunk = arr.chunks[1]
    present = chunk_keys(root, storage_options)
    for p, length in enumerate(lengths):
        for j in range(-(-length // chunk)):
            if f"{p}/{j}" not in present:
                raise IncompleteArchiveError(f"{root}: patch {p} is missing (array 'patches' chunk {p}/{j})")
    return ArchivePatches(root, storage_options, lengths)


def stored_bits(path, storage_options: dict | None = None, contents: ArchiveContents | None = None) -> dict:
    """Bits on disk of each part: basis, mean, residuals, connectivity (including the polygon
    stream, versions 9 and 10), order (including which vertices each patch owns and its ghosts)
    and other (metadata, checksums, patch headers), the total, the number of ghost vertices (what
    cutting into patches costs), and, apart, the polygon stream's bits ("polygons", 0 without)."""
    root = _location(path)
    if is_url(root):
        total = sum(sizes(root, storage_options).values())
    else:
        total = storage_call(lambda: sum(p.stat().st_size for p in root.rglob("*") if p.is_file()),
                             root, "listing its files")
    group = _open_group(root, storage_options)
    header = read_header(root, group)

    def chunk_payload(name):
        try:
            return int(_member(root, group, name).nbytes)
        except IncompleteArchiveError:  # an array this archive does not have
            return 0

    stream_bytes = {name: header["streams"].get(name, [0, 0])[1] for name in STREAM_NAMES}
    for name, (_, length) in header["streams"].items():  # segments': 'basis.k', 'mean.k'
        if name not in STREAM_NAMES:
            stream_bytes[name.split(".")[0]] += length
    parts = {name: 8 * stream_bytes[name] for name in ("connectivity", "order", "residuals", "basis", "mean")}
    # Which triangles form each polygon is connectivity too.
    parts["connectivity"] += 8 * stream_bytes["polygons"]
    parts["basis"] += 8 * chunk_payload("basis")
    parts["mean"] += 8 * chunk_payload("mean")
    ghosts = 0
    version = header["format_version"]
    if layout(version).has("patches"):
        # The caller may already have read (and checked) the archive: do not read it twice.
        contents = contents if contents is not None else read_archive(root, storage_options)
        for fields in _blob_headers(contents, version, str(root)):
            parts["connectivity"] += 8 * fields.get("connectivity_bytes", 0)
            # Which vertices a patch owns, and its ghosts, are vertex-identity information too.
            parts["order"] += 8 * sum(fields.get(f"{name}_bytes", 0)
                                      for name in ("order", "owned", "ghosts", "ghost_flags"))
            parts["residuals"] += 8 * fields["residuals_bytes"]
            ghosts += fields["ghosts"]
    parts["other"] = 8 * total - sum(parts.values())
    parts["total"] = 8 * total
    parts["ghost_vertices"] = ghosts
    parts["polygons"] = 8 * stream_bytes["polygons"]
    return parts


def _blob_headers(contents: ArchiveContents, version: int, what: str):
    """The header fields of every patch blob (from the 'patches' array, only each blob's first bytes are read)."""
    if not layout(version).has("patch_rows"):
        blob = contents.streams["patches"]
        for offset, length in patch_spans(contents.streams["patch_index"], contents.header["patches"], len(blob), what):
            yield unpack_blob(blob[offset:offset + length], what, version)[0]
        return
    patches = contents.patches
    for p in range(len(patches)):
        head = patches.read(p, BLOB_HEADER_MAX) if isinstance(patches, ArchivePatches) else patches[p][:BLOB_HEADER_MAX]
        yield blob_fields(head, f"{what}: patch {p}", version)
