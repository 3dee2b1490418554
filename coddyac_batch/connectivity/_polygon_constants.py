"""Constants and records of the polygon stream, shared by its kernel (``_polygon_kernels.py``)
and its wrappers (``polygon_stream.py``), which read them without importing numba."""

from typing import NamedTuple

import numpy as np

ST_OK = 0
#: More polygons than the triangles left hold.
ST_POLYGONS = 1
#: A sub-stream ended before the walk did.
ST_SYMBOLS = 2
#: A polygon needs more triangles than are left.
ST_SIZE = 3
#: The triangles of a polygon could not be reached from its first one.
ST_GROWTH = 4
#: A polygon's boundary is not one simple cycle.
ST_CYCLE = 5
#: A start rank beyond the polygon's corners.
ST_RANK = 6
#: An explicit polygon names a triangle that is taken or out of range, or a vertex out of range.
ST_EXPLICIT = 7
#: Triangles left in no polygon.
ST_LEFTOVER = 8
#: (encoder only) the walk rebuilds other corners than the input's: code the polygon explicitly.
ST_MISMATCH = 9

# Slots of the sub-stream positions (``pos``) and of the arrays the kernel reads or writes.
SIZES, SIZE_INTS, JOINS_PREDICTED, JOINS, STARTS_PREDICTED, STARTS, EXPLICIT, LONG_RANKS = range(8)

#: Size symbol of a polygon coded explicitly.
SIZE_EXPLICIT = 0
#: Size symbol of a polygon of more than SIZE_SMALLEST_ESCAPED - 1 corners (its size an int).
SIZE_ESCAPE = 15
#: The fewest corners of a polygon whose size is escaped (symbol s < 15 means s + 2 corners).
SIZE_SMALLEST_ESCAPED = 17
#: Start rank symbol of a rank of at least RANK_ESCAPE (the rest an int).
RANK_ESCAPE = 15
#: The one polygon size with a prediction from its neighbours (a quad grid).
PREDICTED_SIZE = 4


class Mesh(NamedTuple):
    """The restored triangles the walk runs over.

    Attributes
    ----------
    faces : (T, 3) int32 or int64
    mates : (3T,) int32 or int64
        The triangle-edge running the other way of each, or -1 (``edge_mates``).
    n_vertices : int
    """

    faces: np.ndarray
    mates: np.ndarray
    n_vertices: int


class Truth(NamedTuple):
    """The input's polygons, which the encoder's walk answers its questions from (the decoder
    passes empty arrays).

    Attributes
    ----------
    polygon_of_face : (T,) int64
        The input polygon of every triangle.
    offsets : (P + 1,) int64
        Where each input polygon starts in ``corners``.
    corners : (sum of sizes,) int64
        The input polygons one after the other, each in its cyclic order.
    triangles : (T,) int64
        Each input polygon's triangles in increasing index, polygon after polygon.
    triangle_offsets : (P + 1,) int64
        Where each input polygon's triangles start in ``triangles``.
    """

    polygon_of_face: np.ndarray
    offsets: np.ndarray
    corners: np.ndarray
    triangles: np.ndarray
    triangle_offsets: np.ndarray


class Streams(NamedTuple):
    """The eight sub-streams (written by the encoder, read by the decoder) and the position in
    each: ``pos[SIZES]`` in ``sizes``, ... (slots in field order).

    Attributes
    ----------
    sizes, joins_predicted, joins, starts_predicted, starts : uint8 arrays
        The symbol sub-streams.
    size_ints, explicit, long_ranks : int64 arrays
        The int sub-streams.
    pos : (8,) int64
        Where the next value of each sub-stream goes or comes from (its length once written).
    """

    sizes: np.ndarray
    size_ints: np.ndarray
    joins_predicted: np.ndarray
    joins: np.ndarray
    starts_predicted: np.ndarray
    starts: np.ndarray
    explicit: np.ndarray
    long_ranks: np.ndarray
    pos: np.ndarray
