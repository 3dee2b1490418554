"""numba helpers of the corner table every connectivity kernel walks (private).

Face ``f`` owns corners ``3f, 3f+1, 3f+2`` in counter-clockwise order; ``cv[c]`` is the vertex
of corner ``c`` and ``co[c]`` its opposite corner: the corner, in the face across the edge
``cv[nx(c)] -> cv[pv(c)]``, that faces the same edge. ``_reference.py`` follows the same
conventions.
"""

from numba import njit


@njit(cache=True, inline="always")
def _nx(c):
    return c + 1 if c % 3 != 2 else c - 2


@njit(cache=True, inline="always")
def _pv(c):
    return c - 1 if c % 3 != 0 else c + 2
