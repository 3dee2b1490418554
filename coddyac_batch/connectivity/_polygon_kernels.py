"""numba kernel of the polygon stream (private; the wrappers and the format: ``polygon_stream.py``,
``docs/format/polygons.md``).

One kernel, :func:`_code_polygons`, both encodes and decodes: the encoder runs the decoder's walk
over the restored triangles and answers each of its questions from the input's polygons (writing
the answer as the next symbol), the decoder reads the answers back. Sharing every step is what
makes them agree: no rule is written twice. The encoder also checks what each polygon would
decode to and codes a polygon the walk cannot rebuild exactly (the wrong corners, a boundary that
is not one simple cycle, triangles the walk cannot reach) explicitly instead, undoing what its
attempt wrote.

Triangle-edge ``e = 3 t + i`` of triangle ``t`` runs from ``faces[t, i]`` to
``faces[t, (i + 1) % 3]``; ``mates[e]`` is the triangle-edge running the other way, or -1.
The kernel returns a status code, never raises. Its arrays travel in records (named tuples,
which numba takes as arguments): the mesh, the encoder's input polygons and the sub-streams the
callers build; the walk's state and one polygon's scratch the kernel allocates. The helpers
taking records are inlined in numba's IR (``inline="always"``): a compiled call takes a
reference to every array of each record it is given, a few dozen atomic counts per polygon
that made the walk twice as slow.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

from coddyac_batch.connectivity._polygon_constants import (  # noqa: F401 - the kernel's names
    EXPLICIT,
    JOINS,
    JOINS_PREDICTED,
    LONG_RANKS,
    PREDICTED_SIZE,
    RANK_ESCAPE,
    SIZE_ESCAPE,
    SIZE_EXPLICIT,
    SIZE_INTS,
    SIZE_SMALLEST_ESCAPED,
    SIZES,
    ST_CYCLE,
    ST_EXPLICIT,
    ST_GROWTH,
    ST_LEFTOVER,
    ST_MISMATCH,
    ST_OK,
    ST_POLYGONS,
    ST_RANK,
    ST_SIZE,
    ST_SYMBOLS,
    STARTS,
    STARTS_PREDICTED,
    Mesh,
    Streams,
    Truth,
)


class _Walk(NamedTuple):
    """What the walk knows of the triangles and polygons so far (int32: vertex ids,
    triangle-edges, 3T < 2**31 by the connectivity coder's bound, and polygon ids all fit, in
    half the memory).

    Attributes
    ----------
    assigned : (T,) int32
        The polygon of each triangle, -1 while in none.
    edge_position : (3T,) int32
        For a triangle-edge on the boundary of a finished implicit polygon, its corner index k
        there (the edge from corner k to k + 1); else -1.
    polygon_size : (P,) int32
        Corners of each finished polygon, 0 for one coded explicitly (it predicts nothing).
    joined : (3T,) uint8
        Whether the walk crossed each triangle-edge.
    tail_edge : (V,) int32
        Scratch of :func:`_boundary` (all -1 between polygons): the boundary edge from a vertex.
    hub_count : (V,) int32
        Scratch of :func:`_boundary` (all 0 between polygons): a vertex's triangles.
    """

    assigned: np.ndarray
    edge_position: np.ndarray
    polygon_size: np.ndarray
    joined: np.ndarray
    tail_edge: np.ndarray
    hub_count: np.ndarray


class _Polygon(NamedTuple):
    """One polygon's scratch, each array as long as the largest polygon allows (the queue
    three times: each triangle queues at most 3 edges).

    Attributes
    ----------
    queue : int32
        The triangle-edges queued for crossing.
    members : int32
        Its triangles.
    cycle : int32
        Its corners along the boundary from ``faces[t0, 0]``.
    cycle_edges : int32
        The triangle-edge from each corner of ``cycle`` to the next.
    hub : bool
        Whether each corner of ``cycle`` is in the most of its triangles.
    ranked : int32
        The cycle indices in the order start ranks count them.
    """

    queue: np.ndarray
    members: np.ndarray
    cycle: np.ndarray
    cycle_edges: np.ndarray
    hub: np.ndarray
    ranked: np.ndarray


@njit(cache=True)
def _head(faces, e):
    t = e // 3
    return faces[t, (e - 3 * t + 1) % 3]


@njit(cache=True)
def _candidate(e, mates, assigned):
    """Whether the walk may cross triangle-edge ``e``: it has a mate in a free triangle."""
    m = mates[e]
    return m >= 0 and assigned[m // 3] < 0


@njit(cache=True, inline="always")
def _neighbour_position(e, p, mates, walk):
    """Where the edge across ``e`` lies in a finished quad of another polygon than ``p`` (its
    corner index k: that quad's edge from corner k to k + 1), or -1."""
    m = mates[e]
    if m < 0:
        return -1
    q = walk.assigned[m // 3]
    if q < 0 or q == p or walk.polygon_size[q] != PREDICTED_SIZE:
        return -1
    return walk.edge_position[m]


@njit(cache=True)
def _read(stream, pos, slot):
    """The next symbol of sub-stream ``slot`` (symbols are never negative), or -1 when it has
    run out."""
    if pos[slot] >= stream.size:
        return -1
    value = np.int64(stream[pos[slot]])
    pos[slot] += 1
    return value


@njit(cache=True)
def _read_int(stream, pos, slot):
    """(whether sub-stream ``slot`` had one more value, the value): ints may be negative."""
    if pos[slot] >= stream.size:
        return False, 0
    value = stream[pos[slot]]
    pos[slot] += 1
    return True, value


@njit(cache=True)
def _write(stream, pos, slot, value):
    stream[pos[slot]] = value
    pos[slot] += 1


@njit(cache=True, inline="always")
def _grow(encoding, p, t0, n, target, mates, walk, polygon, truth, streams):
    """Gather the n - 2 triangles of polygon ``p`` from ``t0``, crossing one edge at a time
    (the encoder answers from ``truth``: whether a triangle is in input polygon ``target``).

    Returns (status, member count, the t0 edge whose neighbour predicted the join, or -1)."""
    assigned, joined = walk.assigned, walk.joined
    queue, members = polygon.queue, polygon.members
    joins_predicted, joins, pos = streams.joins_predicted, streams.joins, streams.pos
    assigned[t0] = p
    members[0] = t0
    count = 1
    predicted, source = -1, -1
    if n == PREDICTED_SIZE:
        # A quad grid written consistently puts the edge a neighbour quad has as its edge k at
        # edge k + 2 here; the fan from corner 0 then fixes the diagonal.
        for i in range(3):
            k = _neighbour_position(3 * t0 + i, p, mates, walk)
            if k >= 0:
                j = (k + 2) % 4
                predicted = 3 * t0 + ((i + 2) % 3 if j % 2 == 0 else (i + 1) % 3)
                source = 3 * t0 + i
                break
    head, tail = 0, 0
    if predicted >= 0 and _candidate(predicted, mates, assigned):
        queue[tail] = predicted
        tail += 1
    for i in range(3):
        e = 3 * t0 + i
        if e != predicted and _candidate(e, mates, assigned):
            queue[tail] = e
            tail += 1
    needed = n - 3
    while needed > 0:
        if head == tail:
            return ST_GROWTH, count, source
        e = queue[head]
        head += 1
        m = mates[e]
        tm = m // 3
        if assigned[tm] >= 0:  # reached another way since it was queued
            continue
        if encoding:
            join = truth.polygon_of_face[tm] == target
            if head < tail:
                _write(joins_predicted if e == predicted else joins, pos,
                       JOINS_PREDICTED if e == predicted else JOINS, 1 if join else 0)
            elif not join:  # the last way out is closed: the walk cannot finish this polygon
                return ST_GROWTH, count, source
        elif head < tail:
            symbol = _read(joins_predicted if e == predicted else joins, pos,
                           JOINS_PREDICTED if e == predicted else JOINS)
            if symbol < 0:
                return ST_SYMBOLS, count, source
            join = symbol == 1
        else:  # the last edge queued: the polygon needs it
            join = True
        if join:
            assigned[tm] = p
            members[count] = tm
            count += 1
            needed -= 1
            joined[e] = 1
            joined[m] = 1
            entry = m - 3 * tm
            for step in (1, 2):
                e2 = 3 * tm + (entry + step) % 3
                if _candidate(e2, mates, assigned):
                    queue[tail] = e2
                    tail += 1
    return ST_OK, count, source


@njit(cache=True, inline="always")
def _boundary(t0, n, count, faces, walk, polygon):
    """The boundary of the gathered triangles as one cycle from ``faces[t0, 0]``: ``cycle[c]``
    the corners, ``cycle_edges[c]`` the triangle-edge from corner c to c + 1, ``hub[c]`` whether
    corner c is in the most triangles. Returns a status (the scratch arrays left clean)."""
    joined, tail_edge, hub_count = walk.joined, walk.tail_edge, walk.hub_count
    members, cycle, cycle_edges, hub = polygon.members, polygon.cycle, polygon.cycle_edges, polygon.hub
    status = ST_OK
    # The n boundary edges: those the walk did not cross. Each corner must start exactly one.
    for k in range(count):
        t = members[k]
        for i in range(3):
            hub_count[faces[t, i]] += 1
            e = 3 * t + i
            if not joined[e]:
                u = faces[t, i]
                if tail_edge[u] >= 0:
                    status = ST_CYCLE
                else:
                    tail_edge[u] = e
    if status == ST_OK:
        start = faces[t0, 0]
        v = start
        for c in range(n):
            e = tail_edge[v]
            if e < 0 or (c > 0 and v == start):
                status = ST_CYCLE
                break
            cycle[c] = v
            cycle_edges[c] = e
            v = _head(faces, e)
        if status == ST_OK and v != start:
            status = ST_CYCLE
    if status == ST_OK:
        most = 0
        for c in range(n):
            most = max(most, hub_count[cycle[c]])
        for c in range(n):
            hub[c] = hub_count[cycle[c]] == most
    for k in range(count):
        t = members[k]
        for i in range(3):
            hub_count[faces[t, i]] = 0
            tail_edge[faces[t, i]] = -1
    return status


@njit(cache=True, inline="always")
def _predicted_start(p, n, source, mates, walk, cycle_edges):
    """Where the polygon's first corner is expected in its cycle, from a neighbour quad (the
    one that predicted the join, else the first across its boundary), or -1."""
    if n != PREDICTED_SIZE:
        return -1
    for c in range(n):
        e = cycle_edges[c]
        if source >= 0 and e != source:
            continue
        k = _neighbour_position(e, p, mates, walk)
        if k >= 0:
            return (c - (k + 2) % 4) % 4
    return -1


@njit(cache=True)
def _rank_corners(n, reference, hub, ranked):
    """The corners in the order start ranks count them: the hubs (a fan's apex, a quad's
    diagonal ends), then the others, each in cycle order from ``reference``."""
    r = 0
    for want in (True, False):
        for k in range(n):
            c = (reference + k) % n
            if hub[c] == want:
                ranked[r] = c
                r += 1


@njit(cache=True, inline="always")
def _implicit(encoding, p, t0, n, target, mesh, walk, polygon, truth, streams):
    """Polygon ``p`` of ``n`` corners rebuilt from its triangles (the encoder's input polygon
    ``target``, -1 for the decoder): returns (status, member count, the cycle index of its first
    corner)."""
    status, count, source = _grow(encoding, p, t0, n, target, mesh.mates, walk, polygon, truth, streams)
    if status != ST_OK:
        return status, count, 0
    status = _boundary(t0, n, count, mesh.faces, walk, polygon)
    if status != ST_OK:
        return status, count, 0
    cycle, ranked = polygon.cycle, polygon.ranked
    predicted = _predicted_start(p, n, source, mesh.mates, walk, polygon.cycle_edges)
    _rank_corners(n, max(predicted, 0), polygon.hub, ranked)
    long_ranks, pos = streams.long_ranks, streams.pos
    ranks, slot = (streams.starts_predicted, STARTS_PREDICTED) if predicted >= 0 else (streams.starts, STARTS)
    if encoding:
        true_first = truth.offsets[target]
        first = -1
        for c in range(n):
            if cycle[c] == truth.corners[true_first]:
                first = c
        if first < 0:
            return ST_MISMATCH, count, 0
        for k in range(n):
            if cycle[(first + k) % n] != truth.corners[true_first + k]:
                return ST_MISMATCH, count, 0
        rank = 0
        while ranked[rank] != first:
            rank += 1
        _write(ranks, pos, slot, min(rank, RANK_ESCAPE))
        if rank >= RANK_ESCAPE:
            _write(long_ranks, pos, LONG_RANKS, rank - RANK_ESCAPE)
        return ST_OK, count, first
    rank = _read(ranks, pos, slot)
    if rank < 0:
        return ST_SYMBOLS, count, 0
    if rank == RANK_ESCAPE:
        there, more = _read_int(long_ranks, pos, LONG_RANKS)
        if not there:
            return ST_SYMBOLS, count, 0
        if more < 0:
            return ST_RANK, count, 0
        rank += more
    if rank >= n:
        return ST_RANK, count, 0
    return ST_OK, count, ranked[rank]


@njit(cache=True)
def _code_polygons(encoding, mesh, n_polygons, largest, truth, streams, out_sizes, out_corners):
    """Walk the restored triangles polygon by polygon (format: docs/format/polygons.md).

    Encoding: the walk answers from ``truth`` (:class:`Truth`) and writes ``streams``
    (:class:`Streams`) from ``streams.pos`` on (``pos`` ends at their lengths). Decoding:
    ``truth`` holds empty arrays, ``streams`` are read, and ``out_sizes`` (P,) and
    ``out_corners`` (T + 2P,) written. ``mesh``: :class:`Mesh`. ``largest``: the most corners of
    a polygon, at least 3 (what the decoder's sizes say; the walk refuses a polygon of more).

    Returns (status, the polygon at fault).
    """
    faces, n_vertices = mesh.faces, mesh.n_vertices
    sizes, size_ints, explicit, pos = streams.sizes, streams.size_ints, streams.explicit, streams.pos
    n_faces = faces.shape[0]
    walk = _Walk(np.full(n_faces, -1, np.int32), np.full(3 * n_faces, -1, np.int32),
                 np.zeros(max(n_polygons, 1), np.int32), np.zeros(3 * n_faces, np.uint8),
                 np.full(n_vertices, -1, np.int32), np.zeros(n_vertices, np.int32))
    assigned, edge_position, polygon_size, joined = walk.assigned, walk.edge_position, walk.polygon_size, walk.joined
    polygon = _Polygon(np.empty(3 * largest, np.int32), np.empty(largest, np.int32), np.empty(largest, np.int32),
                       np.empty(largest, np.int32), np.zeros(largest, np.bool_), np.empty(largest, np.int32))
    members, cycle, cycle_edges = polygon.members, polygon.cycle, polygon.cycle_edges
    saved = np.empty(8, np.int64)
    free = n_faces  # triangles in no polygon yet
    first_free = 0
    corner_at = 0
    previous_corner = 0
    for p in range(n_polygons):
        while first_free < n_faces and assigned[first_free] >= 0:
            first_free += 1
        if first_free == n_faces:
            return ST_POLYGONS, p
        t0 = first_free
        target, true_first = -1, 0
        if encoding:
            target = truth.polygon_of_face[t0]
            true_first = truth.offsets[target]
            n = truth.offsets[target + 1] - true_first
            saved[:] = pos
            explicit_polygon = False
            _write(sizes, pos, SIZES, n - 2 if n < SIZE_SMALLEST_ESCAPED else SIZE_ESCAPE)
            if n >= SIZE_SMALLEST_ESCAPED:
                _write(size_ints, pos, SIZE_INTS, n - SIZE_SMALLEST_ESCAPED)
        else:
            symbol = _read(sizes, pos, SIZES)
            if symbol < 0:
                return ST_SYMBOLS, p
            explicit_polygon = symbol == SIZE_EXPLICIT
            n = symbol + 2
            if explicit_polygon or symbol == SIZE_ESCAPE:
                there, more = _read_int(size_ints, pos, SIZE_INTS)
                if not there:
                    return ST_SYMBOLS, p
                if more < 0:
                    return ST_SIZE, p
                n = more + (3 if explicit_polygon else SIZE_SMALLEST_ESCAPED)
            if n - 2 > free or n > largest:
                return ST_SIZE, p
        if not explicit_polygon:
            status, count, first = _implicit(encoding, p, t0, n, target, mesh, walk, polygon, truth, streams)
            if status == ST_OK:
                for k in range(n):
                    edge_position[cycle_edges[(first + k) % n]] = k
                    if not encoding:
                        out_corners[corner_at + k] = cycle[(first + k) % n]
            elif encoding:
                # Undo the attempt; the polygon is coded explicitly below.
                for k in range(count):
                    t = members[k]
                    assigned[t] = -1
                    for i in range(3):
                        joined[3 * t + i] = 0
                pos[:] = saved
                explicit_polygon = True
            else:
                return status, p
        if explicit_polygon:
            if encoding:
                _write(sizes, pos, SIZES, SIZE_EXPLICIT)
                _write(size_ints, pos, SIZE_INTS, n - 3)
                mine = truth.triangles[truth.triangle_offsets[target]:truth.triangle_offsets[target + 1]]
                assigned[t0] = p
                for k in range(1, n - 2):
                    _write(explicit, pos, EXPLICIT, mine[k] - mine[k - 1] - 1)
                    assigned[mine[k]] = p
                for k in range(n):
                    _write(explicit, pos, EXPLICIT, truth.corners[true_first + k] - previous_corner)
                    previous_corner = truth.corners[true_first + k]
            else:
                assigned[t0] = p
                t = t0
                for _ in range(n - 3):
                    there, gap = _read_int(explicit, pos, EXPLICIT)
                    if not there:
                        return ST_SYMBOLS, p
                    if gap < 0 or gap >= n_faces:
                        return ST_EXPLICIT, p
                    t += gap + 1
                    if t >= n_faces or assigned[t] >= 0:
                        return ST_EXPLICIT, p
                    assigned[t] = p
                for k in range(n):
                    there, delta = _read_int(explicit, pos, EXPLICIT)
                    if not there:
                        return ST_SYMBOLS, p
                    corner = previous_corner + delta
                    if corner < 0 or corner >= n_vertices:
                        return ST_EXPLICIT, p
                    out_corners[corner_at + k] = corner
                    previous_corner = corner
        polygon_size[p] = 0 if explicit_polygon else n
        if not encoding:
            out_sizes[p] = n
        corner_at += n
        free -= n - 2
    if free != 0:
        return ST_LEFTOVER, n_polygons
    return ST_OK, n_polygons
