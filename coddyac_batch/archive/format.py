"""Frozen constants of the archive format (docs/FORMAT.md), and the table of its versions
(:data:`LAYOUTS`): what each version has, by feature. Values here never change meaning; a new
layout gets a new version, and the old ones stay readable."""

from dataclasses import dataclass

#: The version writers write for a sequence in one temporal segment of triangles only (and the
#: version each segment of a segmented archive decodes as: :func:`segment_header`). Writers add
#: the features "segments" and "polygons" to it where the input needs them
#: (:func:`writer_version`: versions 8 to 10).
BASE_VERSION = 7

#: Key of the group attribute holding the archive header.
HEADER_KEY = "coddyac"
#: Key of the optional group attribute describing the input (FORMAT.md section 11): its timing
#: and what was read from it. Informative: decoding never needs it. The key's spelling is frozen
#: (archives carry it); in Python it is the archive's *description* of its input.
DESCRIPTION_KEY = "coddyac_source"
#: The description's lists of frame times (io.base.TIME_LISTS), stored as {"start", "step",
#: "count"} when uniform.
DESCRIPTION_TIME_LISTS = ("times", "time_codes")

#: Byte streams concatenated, in this order, into the ``streams`` array. Every archive has its
#: version's required streams (``LAYOUTS[v].streams``); "basis" and "mean" are streams only when
#: the basis codec is "quantized" (otherwise they are plain arrays of the same names).
STREAM_NAMES = ("connectivity", "order", "polygons", "residuals", "patch_index", "patches", "basis", "mean")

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
#: Every predictor a header may name (each version's: ``LAYOUTS[v].predictors``).
PREDICTORS = ("parallelogram", "multi-parallelogram", "weighted-parallelogram")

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


#: Version 7: the patches fall in runs ("cells"), each with a basis of its own: the header lists
#: them, in patch order, as [patches, basis_size, step] triples; ``basis_size`` is the largest of
#: their sizes (the width of the decoder's coefficient arrays) and the header has no one step.
HEADER_FIELDS_V7 = {k: v for k, v in dict(HEADER_FIELDS, **HEADER_FIELDS_V2).items() if k != "step"}
HEADER_FIELDS_V7["cells"] = list

#: Version 8: temporal segments, each with its own patches (their partition), predictor and cells
#: (so their bases, means and steps): the header lists them in ``segments`` (FORMAT.md section 9);
#: ``frames`` is the sequence's, ``patches`` every segment's together and ``basis_size`` the
#: largest cell's of any segment.
HEADER_FIELDS_V8 = {k: v for k, v in HEADER_FIELDS_V7.items() if k not in ("cells", "predictor", "chunk_vertices")}
HEADER_FIELDS_V8["segments"] = list
#: The fields of each entry of a version-8 header's ``segments``, with their JSON types.
SEGMENT_FIELDS = {"first": int, "frames": int, "chunk_vertices": int, "patches": int, "predictor": str,
                  "cells": list}

#: Versions 9 and 10: versions 7 and 8 with the input's polygons, ``polygons`` of them (the
#: 'polygons' stream, over the triangles the mesh's streams restore: docs/format/polygons.md).
HEADER_FIELDS_V9 = dict(HEADER_FIELDS_V7, polygons=int)
HEADER_FIELDS_V10 = dict(HEADER_FIELDS_V8, polygons=int)

#: Versions 12 to 15: versions 7 to 10 whose vertices are numbered in the order the traversal
#: decodes them, not the input's (``coddyac compress --any-order``): ``vertex_order`` is
#: "traversal", the faces are renumbered alike, and the 'order' stream codes that numbering.
VERTEX_ORDERS = ("traversal",)
HEADER_FIELDS_V12, HEADER_FIELDS_V13, HEADER_FIELDS_V14, HEADER_FIELDS_V15 = (
    dict(fields, vertex_order=str)
    for fields in (HEADER_FIELDS_V7, HEADER_FIELDS_V8, HEADER_FIELDS_V9, HEADER_FIELDS_V10))


#: What a version may have, in the order versions added them (FORMAT.md's table of versions).
FEATURES = {
    "patches": "the vertices cut into patches coded on their own (version 2)",
    "patch_rows": "each patch blob a row of the 'patches' array, written by its task (version 3)",
    "recent_order": "vertex-order mode RECENT and CLERS context orders 3 to 6 (version 4)",
    "partition": "the mesh coded once and its decoded faces cut into patches, whose blobs hold "
                 "residuals only (version 5)",
    "weighted_predictor": "the predictor 'weighted-parallelogram' (version 6)",
    "cells": "runs of patches with a basis, a mean and a step of their own (version 7)",
    "segments": "temporal segments, each coded as a version-7 archive of its frames (version 8)",
    "polygons": "the input's polygons: header field and stream 'polygons' (versions 9 and 10)",
    "patch_meshes": "no whole-mesh streams: each patch blob codes its own connectivity, the global ids "
                    "of its vertices and its ghosts, as versions 3 and 4 did, with version 7's cells "
                    "(version 11)",
    "traversal_order": "the vertices numbered in the traversal's order, not the input's: header field "
                       "'vertex_order' (versions 12 to 15)",
}


@dataclass(frozen=True)
class Layout:
    """What the archives of one format version hold: the one place where the archive layer and
    the readers learn what a version has (the decoding of each version: :mod:`coddyac_batch.codec.readers`).

    features : frozenset of names of :data:`FEATURES`
    header : the header's fields and their JSON types
    streams : the streams every archive of the version has
    blob_streams : the streams of one patch blob, in order (FORMAT.md section 5)
    """

    features: frozenset
    header: dict
    streams: tuple
    blob_streams: tuple = ()

    def has(self, feature: str) -> bool:
        """Whether the version has ``feature`` (a name of :data:`FEATURES`: a misspelt one
        raises KeyError rather than reading as absent)."""
        if feature not in FEATURES:
            raise KeyError(f"no format feature {feature!r} (known: {sorted(FEATURES)})")
        return feature in self.features

    @property
    def predictors(self) -> tuple:
        """The predictors its header may name (FORMAT.md section 6)."""
        return PREDICTORS if self.has("weighted_predictor") else PREDICTORS[:2]


_PATCHED = dict(HEADER_FIELDS, **HEADER_FIELDS_V2)
#: Versions 3 and 4 differ only inside the vertex-order stream (mode RECENT from 4 on).
_GLOBAL_ID_BLOBS = ("connectivity", "order", "ghost_flags", "residuals")
_MESH_STREAMS = ("connectivity", "order", "patch_index")
_POLYGON_STREAMS = ("connectivity", "order", "polygons", "patch_index")
#: Each version's features are those of the one it extends, and what it added.
_V2 = frozenset({"patches"})
_V3 = _V2 | {"patch_rows"}
_V4 = _V3 | {"recent_order"}
_V5 = _V4 | {"partition"}
_V6 = _V5 | {"weighted_predictor"}
_V7 = _V6 | {"cells"}

#: Format version -> its layout: THE table of versions.
LAYOUTS = {
    # one traversal of the whole mesh
    1: Layout(frozenset(), HEADER_FIELDS, ("connectivity", "order", "residuals")),
    # independently coded patches, their blobs back to back in one stream
    2: Layout(_V2, _PATCHED, ("patch_index", "patches"), ("owned", "ghosts", "connectivity", "order", "residuals")),
    # the same, each patch a row of the 'patches' array (written by its task)
    3: Layout(_V3, _PATCHED, ("patch_index",), _GLOBAL_ID_BLOBS),
    4: Layout(_V4, _PATCHED, ("patch_index",), _GLOBAL_ID_BLOBS),
    # the mesh coded whole; patch blobs hold residuals only
    5: Layout(_V5, _PATCHED, _MESH_STREAMS, ("residuals",)),
    # as version 5, and the predictor may weigh each vertex's parallelograms adaptively
    6: Layout(_V6, _PATCHED, _MESH_STREAMS, ("residuals",)),
    # as version 6, and every run of patches (a cell) may have a basis, a mean and a step of its own
    7: Layout(_V7, HEADER_FIELDS_V7, _MESH_STREAMS, ("residuals",)),
    # as version 7 in runs of frames (segments), each cut and coded on its own over one mesh
    8: Layout(_V7 | {"segments"}, HEADER_FIELDS_V8, _MESH_STREAMS, ("residuals",)),
    # as versions 7 and 8, and the polygons the triangles were cut from
    9: Layout(_V7 | {"polygons"}, HEADER_FIELDS_V9, _POLYGON_STREAMS, ("residuals",)),
    10: Layout(_V7 | {"segments", "polygons"}, HEADER_FIELDS_V10, _POLYGON_STREAMS, ("residuals",)),
    # as version 7 without the whole mesh: every patch blob codes its own mesh, as in versions 3
    # and 4, so that neither side ever holds the whole mesh's faces
    11: Layout((_V7 - {"partition"}) | {"patch_meshes"}, HEADER_FIELDS_V7, ("patch_index",), _GLOBAL_ID_BLOBS),
    # as versions 7 to 10, the vertices numbered in the traversal's order (--any-order)
    12: Layout(_V7 | {"traversal_order"}, HEADER_FIELDS_V12, _MESH_STREAMS, ("residuals",)),
    13: Layout(_V7 | {"segments", "traversal_order"}, HEADER_FIELDS_V13, _MESH_STREAMS, ("residuals",)),
    14: Layout(_V7 | {"polygons", "traversal_order"}, HEADER_FIELDS_V14, _POLYGON_STREAMS, ("residuals",)),
    15: Layout(_V7 | {"segments", "polygons", "traversal_order"}, HEADER_FIELDS_V15, _POLYGON_STREAMS,
               ("residuals",)),
}
READABLE_VERSIONS = tuple(LAYOUTS)
#: Features -> the version that has exactly them (no two versions have the same).
_VERSION_OF = {layout.features: version for version, layout in LAYOUTS.items()}


def layout(version: int) -> Layout:
    """The layout of format version ``version`` (one of :data:`READABLE_VERSIONS`)."""
    return LAYOUTS[version]


def layout_of(header: dict) -> Layout:
    """The layout of a header's version (a header the reader checked, or a writer's)."""
    return LAYOUTS[header["format_version"]]


def writer_version(segments: bool = False, polygons: bool = False, patch_meshes: bool = False,
                   traversal_order: bool = False) -> int:
    """The version a writer gives an archive: :data:`BASE_VERSION` with the features
    "segments" (several temporal segments), "polygons" (an input of polygons) and
    "traversal_order" (vertices renumbered by the traversal) where wanted, or, for
    "patch_meshes" (a mesh too large to code whole), version 11, looked up in :data:`LAYOUTS`."""
    wanted = {name for name, needed in (("segments", segments), ("polygons", polygons),
                                        ("traversal_order", traversal_order)) if needed}
    features = LAYOUTS[BASE_VERSION].features | wanted
    if patch_meshes:
        features = (features - {"partition"}) | {"patch_meshes"}
    if features not in _VERSION_OF:
        raise ValueError(f"no format version has the features {sorted(features)}")
    return _VERSION_OF[features]


def contents_version(header: dict, streams) -> int:
    """The version a writer gives an archive of ``header`` and ``streams`` (names): segmented
    where the header lists segments, with polygons where the streams hold them, and with patch
    meshes (version 11) where they hold no whole-mesh connectivity, renumbered by the traversal
    where the header says so."""
    return writer_version("segments" in header, "polygons" in streams, "connectivity" not in streams,
                          "vertex_order" in header)


#: What the writers write (:func:`writer_version`, FORMAT.md's table of versions).
SEGMENTED_VERSION = writer_version(segments=True)
POLYGONS_VERSION = writer_version(polygons=True)
SEGMENTED_POLYGONS_VERSION = writer_version(segments=True, polygons=True)
PATCH_MESHES_VERSION = writer_version(patch_meshes=True)


def version_field(header: dict, name: str, default):
    """The header's field ``name`` where its version has that field (so the reader checked it),
    else ``default``: a field the version lacks may be present, unchecked, and is never read."""
    return header[name] if name in layout_of(header).header else default


@dataclass(frozen=True)
class BasisCell:
    """A run of consecutive patches sharing one basis, mean and step (FORMAT.md section 4).

    first_patch, patches : the run, patches ``first_patch .. first_patch + patches - 1``
    basis_size : N of its basis; step : q of its coefficients
    """

    first_patch: int
    patches: int
    basis_size: int
    step: float


def header_cells(header: dict) -> list[BasisCell]:
    """The archive's cells: the header's list from version 7 on, else one cell of every patch
    (the reader has checked the fields). A segmented header's cells are its segments':
    ``header_cells(segment_header(header, k))``."""
    if not layout_of(header).has("cells"):
        return [BasisCell(0, version_field(header, "patches", 1), header["basis_size"], header["step"])]
    cells, first = [], 0
    for patches, basis_size, step in header["cells"]:
        cells.append(BasisCell(first, patches, basis_size, float(step)))
        first += patches
    return cells


def segment_stream(name: str, k: int) -> str:
    """The name of segment k's stream ``name`` ("basis" or "mean") in a segmented archive."""
    return f"{name}.{k}"


def segment_header(header: dict, k: int) -> dict:
    """Segment k of a segmented header as the :data:`BASE_VERSION` header of an archive of its
    frames alone (what its patches decode with; the reader has checked the fields)."""
    entry = header["segments"][k]
    view = {name: header[name] for name in ("profile", "vertices", "triangles", "basis_codec", "mean", "error")}
    view.update(format_version=BASE_VERSION, frames=entry["frames"], chunk_vertices=entry["chunk_vertices"],
                patches=entry["patches"], predictor=entry["predictor"], cells=entry["cells"],
                basis_size=max(cell[1] for cell in entry["cells"]))
    return view
