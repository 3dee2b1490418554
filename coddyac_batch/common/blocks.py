"""Block sizes that the input layer and the codec both assume (kept here, below both, so that
neither imports the other and the command line can read them without importing either)."""

#: Block size (vertices) of the sources without a natural chunking of their own, and the default
#: ``chunk_vertices`` of the trajectory store ``coddyac ingest`` writes: 8192 vertices x 200
#: frames x 12 bytes = 19 MiB, so a task holding a chunk and its float64 work stays near 100 MB.
DEFAULT_CHUNK_VERTICES = 8192
