"""Frozen constants of the connectivity streams (format version 1).

Every number here is part of the byte format specified in ``docs/format/connectivity.md``;
changing one changes the bytes.  The numba kernels read them as compile-time constants and the
pure-Python reference imports the same names.
"""

# --- connectivity stream -----------------------------------------------------------------------
#: First bytes of a connectivity stream.
CONN_MAGIC = b"CBcn"
#: Format version written by this code (the only one it reads).
CONN_VERSION = 1
#: Header fields of version 1, in stream order (each an unsigned LEB128 varint).
CONN_FIELDS = (
    "n_faces",  # T: faces of the input, extra faces included
    "n_extra",  # faces kept out of the manifold part (repeated index, duplicate vertex set)
    "n_components",  # components of the closed manifold that is traversed
    "n_symbols",  # CLERS symbols (one per traversed triangle that is not a component's first)
    "n_isolated",  # decoded vertices after the traversal vertices
    "clers_order",  # context order (0 to CLERS_MAX_ORDER) of the CLERS symbol stream
    "clers_bytes",  # byte lengths of the sub-streams, in stream order
    "ints_bytes",
    "flips_bytes",
    "extra_bytes",
    "pad_bytes",  # zero bytes closing the stream (see MAX_ITEMS_PER_BYTE)
)
#: n_symbols + n_isolated + 3 * n_extra + n_components must not exceed this many times the whole
#: stream length.  It bounds every allocation of the decoder by the length of its input; the
#: encoder appends zero padding in the (synthetic, perfectly regular) cases that compress better.
MAX_ITEMS_PER_BYTE = 64

#: Highest context order of the CLERS stream (orders 3-6 appear from archive format version 4:
#: a patch's traversal front follows its border, and the previous 5 symbols capture the repeats
#: its corners leave in the string: -19% on the patches of Loop-subdivided meshes).
CLERS_MAX_ORDER = 6
#: Highest CLERS context order of archive format versions 1 to 3.
CLERS_BASE_MAX_ORDER = 2
#: Archive format version from which a CLERS stream may use orders above CLERS_BASE_MAX_ORDER.
CLERS_HIGH_ORDERS_SINCE = 4
#: Orders tried on strings of CLERS_LONG symbols or more (the low orders never win there).
CLERS_LONG = 200_000
CLERS_LONG_ORDERS = (2, 3, 4, 5, 6)

# --- CLERS alphabet (order of the symbols in the adaptive model) --------------------------------
OP_C = 0  # tip is a new vertex
OP_L = 1  # left neighbour already decoded: tip is the loop predecessor of the gate's left end
OP_E = 2  # both neighbours decoded: the loop is a triangle and closes
OP_R = 3  # right neighbour decoded: tip is the loop successor of the gate's right end
OP_S = 4  # split of the current loop, tip offset derived from the symbol string
OP_D = 5  # as C, and the new vertex is a dummy (closes a boundary loop of the input)
OP_X = 6  # split with an explicit tip offset (one int in the side stream)
OP_M = 7  # merge with a pending loop (two ints: stack position from the top, offset in the loop)
N_OPS = 8

#: Contexts of the side-stream ints.
INT_CTX_SPLIT = 0  # X: tip offset k
INT_CTX_STACK = 1  # M: stack position from the top
INT_CTX_OFFSET = 2  # M: offset of the tip from the pending loop's gate
N_INT_CTX = 3

#: Adaptive context order of the flip-flag stream (alphabet 2; absent when no face is flipped).
FLIPS_ORDER = 1

#: Contexts of the extra-face ints (delta of the first vertex to the previous face's first vertex,
#: then second and third minus first).
N_EXTRA_CTX = 3

# --- vertex-order stream ------------------------------------------------------------------------
ORDER_VERSION = 1
#: Predictors of the original id of the next non-dummy decoded vertex.
ORDER_MODE_PREV = 0  # the previous vertex's id
ORDER_MODE_PREV2 = 1  # the previous or the one before (choice coded in the class symbol)
ORDER_MODE_ABS = 2  # none: the id itself (best for a shuffled order)
#: One of the M most recent ids, the slot coded in its own stream; an id far from every slot
#: takes the front slot and pushes the oldest out (several interleaved id ranges, as subdivided
#: meshes number their vertices: old vertices, then each level's edge points).
ORDER_MODE_RECENT = 3
N_ORDER_MODES = 4
#: Archive format version from which a vertex-order stream may use mode RECENT.
ORDER_RECENT_SINCE = 4
#: Slot counts M and "near" thresholds t (|delta - 1| < 2**t) the encoder tries in mode RECENT;
#: a stream may name any M in [ORDER_MIN_SLOTS, ORDER_MAX_SLOTS] and t in [0, ORDER_MAX_EXP + 1].
ORDER_RECENT_SLOTS = (3, 4, 6, 8)
ORDER_RECENT_NEAR_BITS = (10, 14)
ORDER_MIN_SLOTS = 2
ORDER_MAX_SLOTS = 16
#: Class symbols of a difference ``delta = id - prediction``: 0 is delta +1, 1 is delta 0, then
#: 2 + 2*e + sign for the rest (sign 0: delta >= 2, magnitude m = delta - 2; sign 1: delta <= -1,
#: m = -delta - 1; e = bit_length(m + 1) - 1 and the mantissa m + 1 - 2**e goes to the int
#: stream as the signed value mantissa - 2**(e-1), for e >= 1).  In mode PREV2 the symbol is
#: 2 * class + choice.
ORDER_MAX_EXP = 40
ORDER_CLASSES = 2 + 2 * (ORDER_MAX_EXP + 1)

# --- kernel status codes ------------------------------------------------------------------------
ST_OK = 0
ST_BAD_OP = 1  # a symbol outside the alphabet, or an op impossible in the current state
ST_BAD_OFFSET = 2  # split offset / merge operand out of range
ST_OPS_SHORT = 3  # the symbol string ends inside a component
ST_OPS_LONG = 4  # symbols left after the last component
ST_INTS_COUNT = 5  # side ints not consumed exactly
ST_CAPACITY = 6  # a count exceeds what the header promised
ST_INTERNAL = 7  # encoder: the corner table is not a closed oriented manifold (a bug)
