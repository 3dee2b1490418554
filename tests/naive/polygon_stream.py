"""Slow pure-Python twin of the polygon walk (``connectivity/_polygon_kernels.py``), written from
docs/format/polygons.md: dictionaries and sets where the kernel has flat arrays, for tests only.

:func:`decode_walk` reads the eight sub-streams (as lists) and returns the polygons;
:func:`encode_walk` writes them from the input's polygons. Both raise :class:`WalkError` where
the kernel returns a status.
"""

from __future__ import annotations

from collections import Counter, deque

import numpy as np

EXPLICIT, ESCAPE, SMALLEST_ESCAPED, RANK_ESCAPE = 0, 15, 17, 15
STREAMS = ("sizes", "size_ints", "joins_predicted", "joins", "starts_predicted", "starts", "explicit",
           "long_ranks")


class WalkError(Exception):
    """The walk cannot go on (a corrupt stream; for the encoder, a polygon to code explicitly)."""


def mates(faces) -> dict:
    """Triangle-edge -> the triangle-edge running the other way (section 2)."""
    faces = [tuple(int(v) for v in f) for f in np.asarray(faces)]
    proper = [len(set(f)) == 3 for f in faces]
    edge = {}
    count = Counter()
    for t, f in enumerate(faces):
        if not proper[t]:
            continue
        for i in range(3):
            key = (f[i], f[(i + 1) % 3])
            count[key] += 1
            edge[key] = 3 * t + i
    out = {}
    for (u, v), e in edge.items():
        if count[(u, v)] == 1 and count[(v, u)] == 1:
            out[e] = edge[(v, u)]
    return out


class _Reader:
    def __init__(self, streams: dict):
        self.streams = {k: list(v) for k, v in streams.items()}
        self.at = dict.fromkeys(STREAMS, 0)

    def next(self, name: str) -> int:
        if self.at[name] >= len(self.streams[name]):
            raise WalkError(f"{name} ran out")
        self.at[name] += 1
        return int(self.streams[name][self.at[name] - 1])

    def done(self) -> bool:
        return all(self.at[k] == len(self.streams[k]) for k in STREAMS)


class _Writer:
    def __init__(self):
        self.streams = {k: [] for k in STREAMS}

    def put(self, name: str, value: int) -> None:
        self.streams[name].append(int(value))


class _Walk:
    """State shared by both directions: which polygon holds each triangle, and where each
    finished quad's boundary edges lie."""

    def __init__(self, faces):
        self.faces = [tuple(int(v) for v in f) for f in np.asarray(faces)]
        self.mate = mates(faces)
        self.polygon_of = {}
        self.position = {}
        self.size = {}

    def free(self, t):
        return t not in self.polygon_of

    def way_out(self, e):
        return e in self.mate and self.free(self.mate[e] // 3)

    def quad_position(self, e, p):
        m = self.mate.get(e)
        if m is None or self.free(m // 3):
            return None
        q = self.polygon_of[m // 3]
        return self.position.get(m) if q != p and self.size.get(q) == 4 else None

    def gather(self, p, t0, n, decide):
        """The polygon's triangles; ``decide(e, predicted, last)`` gives each decision."""
        members, crossed = [t0], set()
        self.polygon_of[t0] = p
        predicted = source = None
        if n == 4:
            for i in range(3):
                k = self.quad_position(3 * t0 + i, p)
                if k is not None:
                    j = (k + 2) % 4
                    predicted = 3 * t0 + ((i + 2) % 3 if j % 2 == 0 else (i + 1) % 3)
                    source = 3 * t0 + i
                    break
        queue = deque()
        if predicted is not None and self.way_out(predicted):
            queue.append(predicted)
        queue.extend(e for e in (3 * t0, 3 * t0 + 1, 3 * t0 + 2) if e != predicted and self.way_out(e))
        while len(members) < n - 2:
            if not queue:
                raise WalkError("cannot gather")
            e = queue.popleft()
            m = self.mate[e]
            if not self.free(m // 3):
                continue
            if decide(e, e == predicted, not queue):
                t, i = divmod(m, 3)
                self.polygon_of[t] = p
                members.append(t)
                crossed |= {e, m}
                queue.extend(f for f in (3 * t + (i + 1) % 3, 3 * t + (i + 2) % 3) if self.way_out(f))
        return members, crossed, source

    def cycle(self, t0, n, members, crossed):
        starting = {}
        for t in members:
            for i in range(3):
                if 3 * t + i not in crossed:
                    u = self.faces[t][i]
                    if u in starting:
                        raise WalkError("not simple")
                    starting[u] = 3 * t + i
        z, edges = [self.faces[t0][0]], []
        while True:
            e = starting.get(z[-1])
            if e is None:
                raise WalkError("open")
            edges.append(e)
            head = self.faces[e // 3][(e % 3 + 1) % 3]
            if head == z[0]:
                break
            if len(z) == n:
                raise WalkError("too long")
            z.append(head)
        if len(z) != n:
            raise WalkError("too short")
        uses = Counter(v for t in members for v in self.faces[t])
        most = max(uses[v] for v in z)
        return z, edges, [uses[v] == most for v in z]

    def ranking(self, p, n, source, edges, hub):
        predicted = None
        if n == 4:
            for j, e in enumerate(edges):
                if source is not None and e != source:
                    continue
                k = self.quad_position(e, p)
                if k is not None:
                    predicted = (j - (k + 2)) % 4
                    break
        start = predicted or 0
        order = [(start + k) % n for k in range(n)]
        return predicted is not None, [c for c in order if hub[c]] + [c for c in order if not hub[c]]

    def finish(self, p, n, first, edges):
        self.size[p] = n
        for k in range(n):
            self.position[edges[(first + k) % n]] = k


def decode_walk(faces, n_polygons: int, streams: dict, n_vertices: int):
    """(sizes, corners) the sub-streams (lists, :data:`STREAMS`) decode to."""
    walk, read = _Walk(faces), _Reader(streams)
    sizes, corners, previous = [], [], 0
    for p in range(n_polygons):
        free = [t for t in range(len(walk.faces)) if walk.free(t)]
        if not free:
            raise WalkError("no triangle left")
        t0 = free[0]
        symbol = read.next("sizes")
        n = symbol + 2
        if symbol in (EXPLICIT, ESCAPE):
            n = read.next("size_ints") + (3 if symbol == EXPLICIT else SMALLEST_ESCAPED)
        if n - 2 > len(free) or n < 3:
            raise WalkError("too large")
        if symbol == EXPLICIT:
            walk.polygon_of[t0], t = p, t0
            for _ in range(n - 3):
                gap = read.next("explicit")
                t += gap + 1
                if gap < 0 or t >= len(walk.faces) or not walk.free(t):
                    raise WalkError("explicit triangle")
                walk.polygon_of[t] = p
            for _ in range(n):
                previous += read.next("explicit")
                if not 0 <= previous < n_vertices:
                    raise WalkError("explicit corner")
                corners.append(previous)
            walk.size[p] = 0
        else:
            def decide(e, predicted, last):
                return last or read.next("joins_predicted" if predicted else "joins") == 1

            members, crossed, source = walk.gather(p, t0, n, decide)
            z, edges, hub = walk.cycle(t0, n, members, crossed)
            predicted, ranked = walk.ranking(p, n, source, edges, hub)
            rank = read.next("starts_predicted" if predicted else "starts")
            if rank == RANK_ESCAPE:
                rank += read.next("long_ranks")
            if not 0 <= rank < n:
                raise WalkError("rank")
            first = ranked[rank]
            corners += [z[(first + k) % n] for k in range(n)]
            walk.finish(p, n, first, edges)
        sizes.append(n)
    if any(walk.free(t) for t in range(len(walk.faces))) or not read.done():
        raise WalkError("left over")
    return np.array(sizes), np.array(corners, dtype=np.int64)


def encode_walk(faces, sizes, corners, polygon_of_face) -> dict:
    """The sub-streams (lists) of the input's polygons over ``faces``."""
    walk = _Walk(faces)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    truth = [int(q) for q in polygon_of_face]
    triangles_of = {}
    for t, q in enumerate(truth):
        triangles_of.setdefault(q, []).append(t)
    out, previous = _Writer(), 0
    for p in range(len(sizes)):
        t0 = min(t for t in range(len(walk.faces)) if walk.free(t))
        q = truth[t0]
        n = int(sizes[q])
        want = [int(c) for c in corners[offsets[q]:offsets[q + 1]]]
        attempt = _Writer()
        saved = (dict(walk.polygon_of), dict(walk.position), dict(walk.size))

        def decide(e, predicted, last, attempt=attempt, q=q):
            join = truth[walk.mate[e] // 3] == q
            if last and not join:
                raise WalkError("last way out is wrong")
            if not last:
                attempt.put("joins_predicted" if predicted else "joins", join)
            return join

        try:
            attempt.put("sizes", n - 2 if n < SMALLEST_ESCAPED else ESCAPE)
            if n >= SMALLEST_ESCAPED:
                attempt.put("size_ints", n - SMALLEST_ESCAPED)
            members, crossed, source = walk.gather(p, t0, n, decide)
            z, edges, hub = walk.cycle(t0, n, members, crossed)
            if want[0] not in z or [z[(z.index(want[0]) + k) % n] for k in range(n)] != want:
                raise WalkError("other corners")
            predicted, ranked = walk.ranking(p, n, source, edges, hub)
            rank = ranked.index(z.index(want[0]))
            attempt.put("starts_predicted" if predicted else "starts", min(rank, RANK_ESCAPE))
            if rank >= RANK_ESCAPE:
                attempt.put("long_ranks", rank - RANK_ESCAPE)
            walk.finish(p, n, z.index(want[0]), edges)
            for k in STREAMS:
                out.streams[k] += attempt.streams[k]
        except WalkError:
            walk.polygon_of, walk.position, walk.size = saved
            out.put("sizes", EXPLICIT)
            out.put("size_ints", n - 3)
            mine = triangles_of[q]
            for t in mine:
                walk.polygon_of[t] = p
            for a, b in zip(mine, mine[1:]):
                out.put("explicit", b - a - 1)
            for c in want:
                out.put("explicit", c - previous)
                previous = c
            walk.size[p] = 0
    return out.streams
