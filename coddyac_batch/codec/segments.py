"""Temporal segments (format version 8): a long sequence is cut into runs of consecutive frames,
each coded with a basis, mean and coefficients of its own over the one connectivity, so that the
Gram matrix is (3S)^2 for segments of S frames whatever the sequence's length, and a run of
frames decodes from the segments that cover it.

Consecutive segments share a few frames (:data:`SEGMENT_OVERLAP`), where the decoder cross-fades
from one to the next: an animation whose segments were coded independently would otherwise jump
at each border by the difference of two unrelated errors. In a shared frame with weight ``w`` of
the later segment (rising linearly across the overlap), the output is
``float32((1 - w) a + w b)`` of the two segments' float32 frames, in float64 (FORMAT.md section
9). Both sides take the segments, the weights and the covering from here; what a segment is,
and the rules of a layout read from an archive, are the archive layer's
(:mod:`coddyac_batch.archive.header`).
"""

from __future__ import annotations

import numpy as np

from coddyac_batch.archive.header import Segment

#: Frames each pair of consecutive segments shares (their cross-fade).
SEGMENT_OVERLAP = 8
#: Most frames of a segment by default: longer than every shared data set (chicken_crossing's
#: 400 frames) and than a second of performance capture at 240 fps, while its Gram matrix stays
#: at 75 MB (3072^2 float64).
DEFAULT_SEGMENT_FRAMES = 1024
#: The fewest frames a segment length may be. With three or more segments the even cut puts
#: consecutive starts at least about 2 (S - overlap) / 3 apart, which must exceed the overlap for
#: every middle segment to keep a frame of its own (no frame then lies in three segments, and
#: each segment's error has frames it alone answers for): 21 frames for an overlap of 8.
SHORTEST_SEGMENT = (5 * SEGMENT_OVERLAP + 3) // 2


def plan_segments(n_frames: int, segment_frames: int, overlap: int = SEGMENT_OVERLAP) -> list[Segment]:
    """The segments of an ``n_frames`` sequence: one when it has at most ``segment_frames``
    frames; else the fewest segments of at most that many frames, consecutive ones sharing
    ``overlap`` frames, their lengths as even as whole frames allow."""
    if segment_frames < SHORTEST_SEGMENT:
        raise ValueError(f"segments must have at least {SHORTEST_SEGMENT} frames, got {segment_frames}")
    if n_frames <= segment_frames:
        return [Segment(0, n_frames)]
    count = -(-(n_frames - overlap) // (segment_frames - overlap))
    firsts = [(k * (n_frames - overlap)) // count for k in range(count)]
    stops = [f + overlap for f in firsts[1:]] + [n_frames]
    return [Segment(a, b - a) for a, b in zip(firsts, stops)]


def later_weights(earlier: Segment, later: Segment) -> np.ndarray:
    """The later segment's weight in each frame the two share, ``(j + 1) / (L + 1)`` for the
    j-th of L shared frames (float64): neither segment is ever taken alone in a shared frame,
    and the weights step evenly from one to the other."""
    shared = earlier.stop - later.first
    return (np.arange(shared) + 1.0) / (shared + 1.0)


def frame_weights(segments: list[Segment], k: int) -> np.ndarray:
    """Segment k's weight in each of its frames (float64, 1 where no other segment has the
    frame): in every frame the weights of the segments holding it add up to 1, so errors that
    each segment keeps within a budget weighed this way add up to at most the total's."""
    segment = segments[k]
    weights = np.ones(segment.frames)
    if k > 0:
        rising = later_weights(segments[k - 1], segment)
        weights[:len(rising)] = rising
    if k + 1 < len(segments):
        falling = 1.0 - later_weights(segment, segments[k + 1])
        weights[len(weights) - len(falling):] = falling
    return weights


def covering(segments: list[Segment], start: int, stop: int) -> list[int]:
    """The segments holding some frame of ``start .. stop - 1``, in order."""
    return [k for k, s in enumerate(segments) if s.first < stop and start < s.stop]


def pieces(segments: list[Segment], start: int, stop: int):
    """Frames ``start .. stop - 1`` as runs (a, b, k, j): frames a..b-1 are segment k's alone
    (j None) or shared by segments k and j = k + 1."""
    marks = sorted({start, stop, *(x for s in segments for x in (s.first, s.stop) if start < x < stop)})
    for a, b in zip(marks, marks[1:]):
        holding = covering(segments, a, b)
        yield a, b, holding[0], (holding[1] if len(holding) > 1 else None)


def blend(earlier: np.ndarray, later: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``float32((1 - w) a + w b)`` frame by frame, into ``earlier`` ((L, v, 3) float32 each,
    ``weights`` (L,) the later segment's), in float64: the same values on every machine."""
    w = weights[:, None, None]
    np.copyto(earlier, (1.0 - w) * earlier.astype(np.float64) + w * later.astype(np.float64), casting="same_kind")
    return earlier
