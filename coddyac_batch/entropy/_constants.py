"""Frozen constants of the entropy-coding streams (format version 1).

Every number here is part of the byte format specified in ``docs/format/entropy.md``: changing one
changes the bytes, so they are frozen once released.  The numba kernels read them as compile-time
constants and the pure-Python reference imports the same names, so the two cannot drift apart.
"""

# --- range coder (LZMA-style: 32-bit range, 33-bit low with carry propagation) -----------------
#: Renormalise (emit one byte) while ``range < RC_TOP``.
RC_TOP = 1 << 24
#: Initial ``range``; also the mask of a 32-bit word.
RC_INIT_RANGE = 0xFFFFFFFF
#: The flush rounds ``low`` up to a multiple of ``2**RC_FLUSH_ALIGN_BITS``; the stream then ends
#: with the bytes above those bits, and the decoder reads ``RC_FLUSH_SLACK`` zero bytes past it.
RC_FLUSH_ALIGN_BITS = 16
RC_FLUSH_SLACK = 2
#: Raw (probability 1/2) bits are coded in chunks of at most this many bits.
RC_RAW_CHUNK = 16

# --- adaptive frequency models --------------------------------------------------------------
#: Every count starts at 1 (no prior), so no symbol ever has zero probability.
MODEL_INIT = 1
#: Added to the coded symbol's count after coding it.
MODEL_INC = 24
#: When the total count exceeds this, every count c becomes (c + 1) >> 1.  The total at coding
#: time is therefore <= MODEL_LIMIT <= 2**16, so ``range // total >= 2**8`` always.
MODEL_LIMIT = 1 << 13

# --- integer binarisation --------------------------------------------------------------------
#: Zigzag values u < INT_LITERALS are coded directly as symbol u of the context's main model.
INT_LITERALS = 16
#: Main-model symbol meaning "escape": u >= INT_LITERALS follows.
INT_ESCAPE = INT_LITERALS
#: Size of the main model (literals + escape).
INT_MAIN_SYMBOLS = INT_LITERALS + 1
#: Size of the exponent model: e = bit_length(u - INT_LITERALS + 1) - 1 in [0, 62].
INT_EXP_SYMBOLS = 63
#: Largest zigzag value allowed (|v| <= 2**62 - 1).
INT_MAX_ZIGZAG = (1 << 63) - 2
#: Largest |v| accepted by the encoder.
INT_MAX_ABS = (1 << 62) - 1
#: Largest number of contexts accepted by encode_ints / decode_ints (memory: about 330 bytes each).
INT_MAX_CONTEXTS = 1 << 20

# --- residual-matrix contexts ----------------------------------------------------------------
#: Coefficient classes: class(k) = min(k, RES_K_CLASSES - 1).
RES_K_CLASSES = 16
#: Magnitude buckets of a = |r[m, k-1]|, the previous coefficient of the same vertex:
#: bucket = min(bit_length(a), RES_BUCKETS - 1), i.e. a = 0 | 1 | 2..3 | >= 4 (bucket 0 for k = 0).
#: Measured on PCA residuals of three real animations (30 coefficients, ~2 bits/value) this saves
#: about 2 % over coefficient classes alone; finer buckets or more classes gain < 0.1 %.
RES_BUCKETS = 4
#: Number of contexts of the residual matrix stream.
RES_CONTEXTS = RES_K_CLASSES * RES_BUCKETS

# --- symbol streams --------------------------------------------------------------------------
SYM_MAX_ALPHABET = 256
SYM_MAX_ORDER = 6
#: Largest model table of a symbol stream, ``alphabet_size ** (order + 1)`` frequencies (64 MiB,
#: as order 2 of 256 symbols): orders above 2 are for small alphabets (the 8 EdgeBreaker ops: up
#: to order 6).
SYM_MAX_MODEL = 1 << 24

#: Status codes of the kernels, shared with the wrapper and the reference.
ST_OK = 0
ST_OUTPUT_FULL = 1  # encoder: output buffer too small; the returned length is what is needed
ST_TRUNCATED = 2  # decoder: read more than RC_FLUSH_SLACK bytes past the end
ST_BAD_SYMBOL = 3  # decoder: the code value falls outside every symbol of the model
ST_BAD_RAW = 4  # decoder: raw-bits chunk out of range
ST_BAD_VALUE = 5  # decoder: escape decodes to a value with |v| > 2**62 - 1
ST_BAD_END = 6  # decoder: the stream does not end with the canonical flush
ST_BAD_HEAD = 7  # encoder: internal check that the dropped first byte is zero failed
