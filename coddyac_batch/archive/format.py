"""Frozen constants of the archive format (docs/FORMAT.md). Values here never change meaning;
a new layout gets a new FORMAT_VERSION and the old ones stay readable."""

FORMAT_VERSION = 5
READABLE_VERSIONS = (1, 2, 3, 4, 5)

#: Key of the group attribute holding the archive header.
HEADER_KEY = "coddyac"

#: Byte streams concatenated, in this order, into the ``streams`` array. Every archive has its
#: version's required streams; "basis" and "mean" are streams only when the basis codec is
#: "quantized" (otherwise they are plain arrays of the same names).
STREAM_NAMES = ("connectivity", "order", "residuals", "patch_index", "patches", "basis", "mean")
REQUIRED_STREAMS = {
    1: ("connectivity", "order", "residuals"),  # one traversal of the whole mesh
    2: ("patch_index", "patches"),  # independently coded patches (section 5 of FORMAT.md)
    3: ("patch_index",),  # the same, each patch a row of the 'patches' array (written by its task)
    4: ("patch_index",),  # as version 3; vertex-order streams may use mode RECENT
    5: ("connectivity", "order", "patch_index"),  # the mesh coded whole; patch blobs hold residuals
}

#: Versions 3 to 5: patch p is row p of the 2-D uint8 array 'patches' (its first patch_index[p] bytes),
#: stored in chunks of PATCH_CHUNK_BYTES so that tasks writing different patches never share one.
PATCH_CHUNK_BYTES = 1 << 20
#: Row length of the 'patches' array: the largest patch blob a version-3 to -5 archive can hold.
PATCH_ROW_BYTES = 1 << 31
#: zstd level of the 'patches' chunks (the blobs themselves are incompressible; zstd only
#: squeezes out the zero padding after each one).
PATCH_ZSTD_LEVEL = 1

PROFILES = ("default", "paper")
BASIS_CODECS = ("float64", "float32", "quantized")
PREDICTORS = ("parallelogram", "multi-parallelogram")

#: Header fields every version-1 archive has, with their JSON types.
HEADER_FIELDS = {
    "format_version": int,
    "profile": str,
    "frames": int,
    "vertices": int,
    "triangles": int,
    "basis_size": int,
    "step": float,
    "basis_codec": str,
    "predictor": str,
    "mean": bool,
    "streams": dict,
    "error": dict,
}

#: Fields added by version 2 (and kept by versions 3 to 5).
HEADER_FIELDS_V2 = {
    "chunk_vertices": int,
    "patches": int,
}
