"""Format versions 8 and 10 (feature "segments"): temporal segments (FORMAT.md section 9).
Each segment is, to its patches, a version-7 archive of its frames over the mesh coded once for
all of them: :func:`segment_views` gives those archives (sharing the decoded mesh and its
partitions), and everything that decodes a version-7 archive decodes a segment. The decoder
stitches their frames together (:mod:`coddyac_batch.codec.segments`)."""


from __future__ import annotations

from dataclasses import replace

from coddyac_batch.archive.format import layout_of, segment_header, segment_stream
from coddyac_batch.archive.header import Segment


def segments(header: dict) -> list[Segment]:
    """The header's segments (one of every frame in a version without them)."""
    if not layout_of(header).has("segments"):
        return [Segment(0, header["frames"])]
    return [Segment(e["first"], e["frames"]) for e in header["segments"]]


def segment_views(contents) -> list:
    """Each segment of ``contents`` as the ArchiveContents of a version-7 archive of its frames
    (the contents itself in a version without segments). The views share ``contents.derived``."""
    header = contents.header
    if not layout_of(header).has("segments"):
        return [contents]
    views, first_patch = [], 0
    for k in range(len(header["segments"])):
        view_header = segment_header(header, k)
        count = view_header["patches"]
        streams = {name: contents.streams[name] for name in ("connectivity", "order")}
        for name in ("basis", "mean"):
            if segment_stream(name, k) in contents.streams:
                streams[name] = contents.streams[segment_stream(name, k)]
        patches = contents.patches
        if patches is not None:
            patches = patches[first_patch:first_patch + count] if isinstance(patches, list) else \
                patches.rows(first_patch, count)
        views.append(replace(contents, header=view_header, streams=streams, patches=patches,
                             derived=contents.derived))
        first_patch += count
    return views
