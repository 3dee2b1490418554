"""numba kernels of the vertex-order stream (private; the wrapper is ``vertex_order.py``): the
deltas of modes PREV/PREV2 undone, and mode RECENT's slots and differences both ways.
"""

import numpy as np
from numba import njit


# ----------------------------------------------------------------------------- vertex order
@njit(cache=True, nogil=True)
def _order_undelta(mode, delta, choice, out):
    """Original ids from coded differences (inverse of ``vertex_order._differences``).

    Parameters
    ----------
    mode : int
        ORDER_MODE_PREV (prediction: previous id), ORDER_MODE_PREV2 (previous, or the one before
        where ``choice`` is 1) or ORDER_MODE_ABS (prediction -1: the id itself plus one).
    delta : (n,) int64
        ``id - prediction``.
    choice : (n,) uint8
    out : (n,) int64, out
    """
    p1 = -1
    p2 = -1
    for i in range(delta.size):
        if mode == 0:
            pred = p1
        elif mode == 1:
            pred = p2 if choice[i] else p1
        else:
            pred = -1
        v = pred + delta[i]
        out[i] = v
        p2 = p1
        p1 = v


@njit(cache=True, nogil=True, inline="always")
def _recent_update(cache, slot, delta, near_bits, value):
    """Mode RECENT's cache after coding ``value`` from ``slot``: a near id takes over its slot,
    a far one evicts the oldest; either way ``value`` moves to the front."""
    last = slot if abs(delta - 1) < (np.int64(1) << near_bits) else cache.size - 1
    for j in range(last, 0, -1):
        cache[j] = cache[j - 1]
    cache[0] = value


@njit(cache=True, nogil=True)
def _order_recent(ids, n_slots, near_bits, slot, delta):
    """Mode RECENT's slots and differences of ``ids`` (encoder; inverse: ``_order_unrecent``).

    Each id takes the slot whose id it is closest to, in the class sense ``|delta - 1|``
    (ties: the front-most slot). ``slot`` (uint8) and ``delta`` (int64) are filled in.
    """
    cache = np.full(n_slots, -1, np.int64)
    for i in range(ids.size):
        x = ids[i]
        best = 0
        best_cost = abs(x - cache[0] - 1)
        for j in range(1, n_slots):
            cost = abs(x - cache[j] - 1)
            if cost < best_cost:
                best = j
                best_cost = cost
        slot[i] = best
        delta[i] = x - cache[best]
        _recent_update(cache, best, delta[i], near_bits, x)


@njit(cache=True, nogil=True)
def _order_unrecent(slot, delta, n_slots, near_bits, out):
    """Ids from mode RECENT's slots (each ``< n_slots``) and differences."""
    cache = np.full(n_slots, -1, np.int64)
    for i in range(delta.size):
        x = cache[slot[i]] + delta[i]
        out[i] = x
        _recent_update(cache, slot[i], delta[i], near_bits, x)
