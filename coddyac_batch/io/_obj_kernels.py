"""numba kernel of the plain OBJ connectivity reader (:func:`coddyac_batch.io.mesh.read_obj_connectivity`).

One pass over a block of whole lines counts the ``v`` lines and parses the ``f`` lines of three
integer references (1-based, or negative: counted back from the vertices read so far) into a
preallocated table. A line of any other kind, a reference with a ``/``, a face of other than
three corners or an index out of int32 stops the scan with ST_OTHER: the caller then reads the
file the general way. Every loop advances ``i`` and stops at the block's end, whatever the bytes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: The block was read whole.
ST_OK = 0
#: Something the plain reader does not read: the file goes to the general reader.
ST_OTHER = 1

_TAB, _NEWLINE, _RETURN, _SPACE, _HASH, _MINUS = 9, 10, 13, 32, 35, 45
_F, _S, _V = 102, 115, 118
_LARGEST = 2**31 - 1


@njit(cache=True, nogil=True)
def _blank(c):
    return c == _SPACE or c == _TAB


@njit(cache=True, nogil=True)
def _ends_word(c):
    return c == _SPACE or c == _TAB or c == _NEWLINE or c == _RETURN or c == _HASH


@njit(cache=True, nogil=True)
def _line_end(buf, i):
    """The index after the newline that ends the line holding ``i`` (or the block's end)."""
    n = len(buf)
    while i < n and buf[i] != _NEWLINE:
        i += 1
    return i + 1


@njit(cache=True, nogil=True)
def _scan_obj(buf, faces, n_vertices):
    """Count the vertices and read the triangles of ``buf`` (uint8, whole lines).

    Parameters
    ----------
    buf : (B,) uint8
    faces : (B // 8 + 1, 3) int32, filled from row 0 (a face line takes at least 8 bytes)
    n_vertices : int, the ``v`` lines of the blocks before this one

    Returns
    -------
    status, faces read, vertices counted (this block's and the ones before)
    """
    n = len(buf)
    i = 0
    n_faces = 0
    while i < n:
        while i < n and _blank(buf[i]):
            i += 1
        if i >= n:
            break
        c = buf[i]
        if c == _NEWLINE or c == _RETURN or c == _HASH:
            i = _line_end(buf, i)
            continue
        follows_blank = i + 1 < n and _blank(buf[i + 1])
        if c == _V and follows_blank:
            n_vertices += 1
            i = _line_end(buf, i)
            continue
        if c == _S and follows_blank:  # smoothing groups change nothing of the connectivity
            i = _line_end(buf, i)
            continue
        if c != _F or not follows_blank:
            return ST_OTHER, n_faces, n_vertices
        i += 1
        corners = 0
        while True:
            while i < n and _blank(buf[i]):
                i += 1
            if i >= n or buf[i] == _NEWLINE or buf[i] == _RETURN or buf[i] == _HASH:
                break
            negative = buf[i] == _MINUS
            if negative:
                i += 1
            start = i
            value = 0
            while i < n and 48 <= buf[i] <= 57:
                value = value * 10 + (buf[i] - 48)
                if value > _LARGEST:
                    return ST_OTHER, n_faces, n_vertices
                i += 1
            if i == start or (i < n and not _ends_word(buf[i])) or corners == 3 or value == 0:
                return ST_OTHER, n_faces, n_vertices
            index = n_vertices - value if negative else value - 1
            if index < 0:
                return ST_OTHER, n_faces, n_vertices
            faces[n_faces, corners] = index
            corners += 1
        if corners != 3:
            return ST_OTHER, n_faces, n_vertices
        n_faces += 1
        i = _line_end(buf, i)
    return ST_OK, n_faces, n_vertices


def scan_obj(buf: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray, int]:
    """(status, the block's faces (T, 3) int32, vertices counted so far) of whole lines ``buf``."""
    faces = np.empty((len(buf) // 8 + 1, 3), np.int32)
    status, n_faces, n_vertices = _scan_obj(buf, faces, n_vertices)
    return status, faces[:n_faces].copy(), n_vertices
