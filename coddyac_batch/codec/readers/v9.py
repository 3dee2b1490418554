"""Format versions 9 and 10: versions 7 and 8 with the input's polygons. Their patches and
segments decode as those of versions 7 and 8 do (a version-9 archive's pieces through the
version-7 reader, a version-10 archive's segments as version-7 views); the 'polygons' stream
glues the mesh's restored triangles back into the input's polygons
(:func:`coddyac_batch.connectivity.polygon_stream.decode_polygons`, docs/format/polygons.md)."""

from __future__ import annotations

import numpy as np

from coddyac_batch.archive.format import layout_of
from coddyac_batch.codec.readers.v5 import restored_faces
from coddyac_batch.connectivity.polygon_stream import decode_polygons
from coddyac_batch.errors import CorruptArchiveError


def mesh_polygons(contents, where: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The input's polygons, (sizes (P,) int32, corners (sum(sizes),) int64), where the archive
    holds them (None for an archive of triangles); decoded once for every view sharing the mesh."""
    h = contents.header
    if not layout_of(h).has("polygons"):
        return None
    if "polygons" not in contents.derived:
        faces = restored_faces(contents, where)
        sizes, corners = decode_polygons(contents.streams["polygons"], faces, h["vertices"],
                                         f"{where}: stream 'polygons'")
        if len(sizes) != h["polygons"]:
            raise CorruptArchiveError(f"{where}: stream 'polygons' holds {len(sizes)} polygons, "
                                      f"the header says {h['polygons']}")
        contents.derived["polygons"] = sizes, corners
    return contents.derived["polygons"]
