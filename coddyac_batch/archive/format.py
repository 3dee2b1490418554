"""Frozen constants of the archive format (docs/FORMAT.md). Values here never change meaning;
a new layout gets a new FORMAT_VERSION and the old ones stay readable."""

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)

#: Key of the group attribute holding the archive header.
HEADER_KEY = "coddyac"

#: Byte streams concatenated, in this order, into the ``streams`` array. Every archive has its
#: version's required streams; "basis" and "mean" are streams only when the basis codec is
#: "quantized" (otherwise they are plain arrays of the same names).
STREAM_NAMES = ("connectivity", "order", "residuals", "patch_index", "patches", "basis", "mean")
REQUIRED_STREAMS = {
    1: ("connectivity", "order", "residuals"),  # one traversal of the whole mesh
    2: ("patch_index", "patches"),  # independently coded patches (section 5 of FORMAT.md)
}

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

#: Fields added by version 2.
HEADER_FIELDS_V2 = {
    "chunk_vertices": int,
    "patches": int,
}
