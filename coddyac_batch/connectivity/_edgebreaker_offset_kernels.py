"""numba kernels of the split offsets implied by an EdgeBreaker CLERS string (private; public
wrappers in ``codec.py``): the encoder derives them to choose S or X, the decoder to read an S.
The kernels never raise: they return a status code from ``_constants``. They release the GIL
(``nogil=True``), so that worker threads code several patches at once.
"""

import numpy as np
from numba import njit

from coddyac_batch.connectivity._constants import (
    OP_E,
    OP_L,
    OP_M,
    OP_R,
    OP_S,
    OP_X,
    ST_BAD_OFFSET,
    ST_BAD_OP,
    ST_INTS_COUNT,
    ST_OK,
)


@njit(cache=True, nogil=True)
def _op_delta(op):
    # Change of the total number of loop edges caused by one op.
    if op == OP_L or op == OP_R:
        return -1
    if op == OP_E:
        return -3
    return 1


@njit(cache=True, nogil=True)
def _derive_offsets(ops, ints, derived):
    """Split offsets implied by the CLERS string itself (Rossignac's observation).

    The right branch of a split processes a loop of ``n`` edges; over that branch
    C, D, S, X and M add one edge each, L and R remove one and E removes three, so
    ``n = -(sum of the changes)``, and the tip sits ``n - 1`` occurrences after the gate's right
    end.  The branch ends with the E after which the decoder pops that split's pending loop,
    so one pass with the decoder's stack (M kills an entry in place, pops skip killed entries)
    finds every branch end.

    Parameters
    ----------
    ops : (n,) uint8
        CLERS string (S and X are treated alike, so choosing X never changes a derived value).
    ints : (m,) int64
        Side ints in op order: one per X, two per M (stack position from the top, offset).
    derived : (n,) int64, out
        The derived offset at each S or X whose branch ends, else -1.

    Returns
    -------
    int
        ST_OK, or a status code when the string or the M operands are inconsistent.
    """
    n = ops.size
    st_op = np.empty(n + 1, np.int64)
    st_sum = np.empty(n + 1, np.int64)
    st_alive = np.empty(n + 1, np.uint8)
    sp = 0
    total = 0
    ii = 0
    for i in range(n):
        derived[i] = -1
    for i in range(n):
        op = ops[i]
        if op > OP_M:
            return ST_BAD_OP
        total += _op_delta(op)
        if op == OP_S or op == OP_X:
            if op == OP_X:
                ii += 1
            st_op[sp] = i
            st_sum[sp] = total
            st_alive[sp] = 1
            sp += 1
        elif op == OP_M:
            if ii + 1 >= ints.size:
                return ST_INTS_COUNT
            s = ints[ii]
            ii += 2
            if s < 0 or s >= sp:
                return ST_BAD_OFFSET
            pos = sp - 1 - s
            if st_alive[pos] == 0:
                return ST_BAD_OFFSET
            st_alive[pos] = 0
        elif op == OP_E:
            while sp > 0:
                sp -= 1
                if st_alive[sp]:
                    derived[st_op[sp]] = -(total - st_sum[sp]) - 1
                    break
    if ii > ints.size:
        return ST_INTS_COUNT
    return ST_OK
