"""Stream features are refused in archives whose format version predates them: CLERS context
orders 3 to 6 and vertex-order mode RECENT appear in version 4 (docs/format/connectivity.md).
Each case takes a golden archive, recodes one stream with the newer feature, and checks that
its own version refuses it, naming the stream, while version 4 (where the layout is the same)
decodes it to the golden result."""

from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.archive import read_archive
from coddyac_batch.archive.blob import pack_blob, patch_index, patch_spans, unpack_blob
from coddyac_batch.codec import decoder
from coddyac_batch.connectivity import decode_connectivity, decode_vertex_order
from coddyac_batch.connectivity.vertex_order import _encode_recent
from coddyac_batch.errors import CorruptArchiveError
from fuzz.corpus import with_clers_order

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _as_recent(order_stream: bytes, connectivity_stream: bytes, n_original: int, complete: bool) -> bytes:
    """The same vertex order coded in mode RECENT (3 slots, threshold 10)."""
    decoded = decode_connectivity(connectivity_stream)
    ids = decode_vertex_order(order_stream, decoded, n_original, complete=complete)
    return _encode_recent(ids[ids >= 0], 3, 10)


def _patched_contents(version: int):
    """A golden archive of several patches, its blobs in memory."""
    contents = read_archive(FIXTURES / f"v{version}" / "messy-patches.zarr")
    if version == 2:
        spans = patch_spans(contents.streams["patch_index"], contents.header["patches"],
                            len(contents.streams["patches"]), "v2")
        contents.patches = [contents.streams["patches"][o:o + n] for o, n in spans]
    else:
        contents.patches = [contents.patches[p] for p in range(len(contents.patches))]
    return contents


def _replace_blob(contents, p: int, blob: bytes) -> None:
    contents.patches[p] = blob
    if contents.header["format_version"] == 2:  # the blobs live in the streams
        contents.streams = dict(contents.streams, patches=b"".join(contents.patches),
                                patch_index=patch_index(map(len, contents.patches)))


def _recode_patch(contents, p: int, stream: str) -> None:
    """Patch ``p``'s connectivity at CLERS order 4, or its vertex order in mode RECENT."""
    version = contents.header["format_version"]
    fields, streams = unpack_blob(contents.patches[p], "patch", version)
    if stream == "connectivity":
        streams["connectivity"] = with_clers_order(streams["connectivity"], 4)
    elif version == 2:  # local ids, every one present
        streams["order"] = _as_recent(streams["order"], streams["connectivity"],
                                      fields["owned"] + fields["ghosts"], True)
    else:  # global ids, a subset of the mesh's
        streams["order"] = _as_recent(streams["order"], streams["connectivity"], contents.header["vertices"], False)
    _replace_blob(contents, p, pack_blob(fields["owned"], fields["ghosts"], streams.values()))


def _decode(contents):
    return decoder.decode(contents)


@pytest.mark.parametrize("order", [3, 4, 6])
def test_a_connectivity_stream_names_the_version_its_clers_order_needs(order):
    stream = read_archive(FIXTURES / "v1" / "messy-default.zarr").streams["connectivity"]
    recoded = with_clers_order(stream, order)
    for version in (1, 2, 3):
        with pytest.raises(CorruptArchiveError, match=f"connectivity stream: CLERS context order {order} "
                                                      f"appears from archive format version 4 on"):
            decode_connectivity(recoded, version)
    expected = decode_connectivity(stream)
    for version in (4, 5, None):
        assert np.array_equal(decode_connectivity(recoded, version).traversal_faces, expected.traversal_faces)


def test_low_clers_orders_are_accepted_by_every_version():
    stream = read_archive(FIXTURES / "v1" / "messy-default.zarr").streams["connectivity"]
    for order in (0, 1, 2):
        decode_connectivity(with_clers_order(stream, order), 1)


def test_a_vertex_order_stream_names_the_version_mode_recent_needs():
    contents = read_archive(FIXTURES / "v1" / "messy-default.zarr")
    n = contents.header["vertices"]
    recent = _as_recent(contents.streams["order"], contents.streams["connectivity"], n, True)
    decoded = decode_connectivity(contents.streams["connectivity"])
    for version in (1, 2, 3):
        with pytest.raises(CorruptArchiveError, match="vertex-order stream: mode RECENT appears from archive "
                                                      "format version 4 on, this archive is version"):
            decode_vertex_order(recent, decoded, n, format_version=version)
    expected = decode_vertex_order(contents.streams["order"], decoded, n)
    for version in (4, 5, None):
        assert np.array_equal(decode_vertex_order(recent, decoded, n, format_version=version), expected)


@pytest.mark.parametrize("stream,match", [("connectivity", "connectivity stream: CLERS context order 3"),
                                          ("order", "vertex-order stream: mode RECENT")])
def test_a_version_1_archive_refuses_version_4_streams(stream, match):
    contents = read_archive(FIXTURES / "v1" / "messy-default.zarr")
    if stream == "connectivity":
        recoded = with_clers_order(contents.streams["connectivity"], 3)
    else:
        recoded = _as_recent(contents.streams["order"], contents.streams["connectivity"],
                             contents.header["vertices"], True)
    contents.streams = dict(contents.streams, **{stream: recoded})
    with pytest.raises(CorruptArchiveError, match=match):
        _decode(contents)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("stream,match", [("connectivity", "connectivity stream: CLERS context order 4"),
                                          ("order", "vertex-order stream: mode RECENT")])
def test_a_patch_of_an_older_archive_refuses_version_4_streams(version, stream, match):
    contents = _patched_contents(version)
    _recode_patch(contents, 1, stream)
    with pytest.raises(CorruptArchiveError, match=match + f".*this archive is version {version}"):
        _decode(contents)


@pytest.mark.parametrize("stream", ["connectivity", "order"])
def test_the_same_patch_decodes_in_a_version_4_archive(stream):
    """Versions 3 and 4 share the blob layout: relabelled 4, the recoded v3 archive decodes as
    the golden one did, so the refusal above is the version check and nothing else."""
    golden = _decode(_patched_contents(3))
    contents = _patched_contents(3)
    _recode_patch(contents, 1, stream)
    contents.header = dict(contents.header, format_version=4)
    vertices, faces = _decode(contents)
    assert np.array_equal(vertices, golden[0]) and np.array_equal(faces, golden[1])
