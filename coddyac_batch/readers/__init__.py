"""The archive's readers, one module per format version, behind one table: the decoder asks
:func:`reader_for` and never which version it reads. Old versions' modules are frozen (their
writers are gone; the golden fixtures in tests/fixtures/vN keep them honest). A new version is a
new module and one entry here (and one in :data:`coddyac_batch.archive.format.LAYOUTS`)."""

from __future__ import annotations

from coddyac_batch.readers import v1, v2, v3, v5, v7
from coddyac_batch.readers.job import PatchJob, VersionReader, read_source, stored_bytes
from coddyac_batch.readers.v8 import segment_views, segments
from coddyac_batch.readers.v9 import mesh_polygons

#: Format version -> its reader (3 and 4 differ only inside the vertex-order stream, 5 and 6 only
#: in the predictors a header may name, which the archive layer checks; 9 only in its polygons,
#: which :func:`mesh_polygons` decodes).
READERS = {1: v1.READER, 2: v2.READER, 3: v3.READER, 4: v3.READER, 5: v5.READER, 6: v5.READER,
           7: v7.READER, 9: v7.READER}
#: Versions read through their segments' views (:func:`segment_views`), each a version-7 archive.
SEGMENTED_VERSIONS = (8, 10)


def reader_for(version: int) -> VersionReader:
    """The reader of ``version`` (one of ``archive.format.READABLE_VERSIONS``: the archive layer
    has refused every other before the decoder sees the header)."""
    return READERS[version]


__all__ = ["READERS", "SEGMENTED_VERSIONS", "PatchJob", "VersionReader", "mesh_polygons", "read_source", "reader_for",
           "segment_views", "segments", "stored_bytes"]
