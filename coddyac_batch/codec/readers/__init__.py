"""The archive's readers, one module per format version, behind one table: the decoder asks
:func:`reader_for` and never which version it reads. Old versions' modules are frozen (their
writers are gone; the golden fixtures in tests/fixtures/vN keep them honest). Which module
reads a version follows from its features (:data:`coddyac_batch.archive.format.LAYOUTS`): a new
version is a new entry there, and a new module here where it decodes its pieces differently."""

from __future__ import annotations

from coddyac_batch.archive.format import LAYOUTS
from coddyac_batch.codec.readers import v1, v2, v3, v5, v7, v11
from coddyac_batch.codec.readers.job import PatchJob, VersionReader, read_blob, stored_bytes
from coddyac_batch.codec.readers.v8 import segment_views, segments
from coddyac_batch.codec.readers.v9 import mesh_polygons

#: The reader of a version's pieces: that of the first of these features it has, else version
#: 1's. The features left out are read elsewhere: "recent_order" inside the connectivity decoder
#: (versions 3 and 4 share a reader), "weighted_predictor" by the archive layer's header check
#: (5 and 6), "polygons" by :func:`mesh_polygons` (7 and 9), "segments" by :func:`segment_views`.
_READER_OF_FEATURE = (("patch_meshes", v11.READER), ("cells", v7.READER), ("partition", v5.READER),
                      ("patch_rows", v3.READER), ("patches", v2.READER))

#: Format version -> its reader, for every version whose archives decode as they are.
READERS = {version: next((reader for feature, reader in _READER_OF_FEATURE if layout.has(feature)), v1.READER)
           for version, layout in LAYOUTS.items() if not layout.has("segments")}
#: Versions read through their segments' views (:func:`segment_views`), each an archive of
#: ``archive.format.BASE_VERSION``.
SEGMENTED_VERSIONS = tuple(version for version, layout in LAYOUTS.items() if layout.has("segments"))


def reader_for(version: int) -> VersionReader:
    """The reader of ``version`` (one of ``archive.format.READABLE_VERSIONS``: the archive layer
    has refused every other before the decoder sees the header)."""
    return READERS[version]


__all__ = ["READERS", "SEGMENTED_VERSIONS", "PatchJob", "VersionReader", "mesh_polygons", "read_blob", "reader_for",
           "segment_views", "segments", "stored_bytes"]
