"""numba kernels of the adaptive range coder (private; see ``coder.py`` for the public API).

Byte format: ``docs/format/entropy.md``.  The pure-Python twin of every kernel is in
``_reference.py``; the tests compare them byte for byte.

All kernels take contiguous typed arrays allocated by the wrapper (models, output) and return
status codes, never raise.

Performance notes (why the code looks the way it does):

* The per-symbol hot path (cumulative scan, one division, model update, decoder byte input) is
  written out inside each kernel.  Passing arrays to helpers that numba inlines makes it emit a
  reference-count increment/decrement pair (atomic) per call, which cost 2-3x in throughput.
* Rare paths (encoder byte output with carry propagation, model halving, escape raw bits) are
  helpers: they run once per output byte or less.
* The four stream kernels release the GIL (``nogil=True``), so threads (dask) can code several
  streams at once.
* Models are flat int32 arrays: row ``r`` of width ``w`` starts at ``base``; ``tot[r]`` is its
  total.  The wrapper builds them (:func:`coddyac_batch.entropy.coder._int_models`), and the
  invariant ``tot[r] == sum(row)`` that bounds the decoder's scan is maintained here only.

Note on ``cache=True``: numba's cache is keyed on this file, not on ``_constants.py``; the
constants are frozen by the format, and anyone changing them for an experiment must clear
``__pycache__``.
"""

import numpy as np
from numba import njit

from coddyac_batch.entropy._constants import (
    INT_ESCAPE,
    INT_EXP_SYMBOLS,
    INT_LITERALS,
    INT_MAIN_SYMBOLS,
    INT_MAX_ZIGZAG,
    MODEL_INC,
    MODEL_LIMIT,
    RC_FLUSH_ALIGN_BITS,
    RC_FLUSH_SLACK,
    RC_INIT_RANGE,
    RC_RAW_CHUNK,
    RC_TOP,
    RES_BUCKETS,
    RES_K_CLASSES,
    ST_BAD_END,
    ST_BAD_HEAD,
    ST_BAD_RAW,
    ST_BAD_SYMBOL,
    ST_BAD_VALUE,
    ST_OK,
    ST_OUTPUT_FULL,
    ST_TRUNCATED,
)

if RES_BUCKETS != 4:  # pragma: no cover - _res_bucket below is written for 4 buckets
    raise ImportError("_res_bucket assumes RES_BUCKETS == 4")

_LOW_MASK24 = (1 << 24) - 1
_FLUSH_ADD = (1 << RC_FLUSH_ALIGN_BITS) - 1
_MASK32 = 0xFFFFFFFF
# Largest w = u - (INT_LITERALS - 1) with u <= INT_MAX_ZIGZAG.
_MAX_W = INT_MAX_ZIGZAG - (INT_LITERALS - 1)


# ----------------------------------------------------------------------------- shared helpers
@njit(cache=True)
def _udiv(a, b):
    # Both operands are non-negative and b > 0; unsigned division skips the sign fix-ups of
    # Python floor division (decoder +20 % measured). Cast back so no uint64/int64 mixing
    # (which numba would promote to float64) reaches the callers.
    return np.int64(np.uint64(a) // np.uint64(b))


@njit(cache=True)
def _shift_low(low, cache, csize, out, pos):
    """LZMA ShiftLow: move the top byte of ``low`` out; returns (low, cache, csize, pos).

    A byte is final only once no carry can reach it, so the last byte and the run of 0xFF after it
    stay pending (``cache`` and ``csize - 1`` bytes of 0xFF).  Writes past ``out`` are counted in
    ``pos`` but not stored.
    """
    if low < 0xFF000000 or low > _MASK32:
        carry = low >> 32
        b = cache
        while True:
            if pos < out.size:
                out[pos] = (b + carry) & 0xFF
            pos += 1
            b = 0xFF
            csize -= 1
            if csize == 0:
                break
        cache = (low >> 24) & 0xFF
    csize += 1
    low = (low & _LOW_MASK24) << 8
    return low, cache, csize, pos


@njit(cache=True)
def _halve(freq, base, nsym):
    """Halve a model row (c -> (c + 1) >> 1, so no count reaches 0); returns the new total."""
    t = 0
    for j in range(base, base + nsym):
        x = (freq[j] + 1) >> 1
        freq[j] = x
        t += x
    return t


@njit(cache=True)
def _enc_raw_bits(low, rng, cache, csize, pos, out, w, e):
    """Code the ``e`` low bits of ``w`` at probability 1/2, MSB first, in chunks of <= 16 bits."""
    rem = e
    while rem > 0:
        k = rem if rem < RC_RAW_CHUNK else RC_RAW_CHUNK
        rem -= k
        rng >>= k
        low += ((w >> rem) & ((1 << k) - 1)) * rng
        while rng < RC_TOP:
            rng <<= 8
            low, cache, csize, pos = _shift_low(low, cache, csize, out, pos)
    return low, rng, cache, csize, pos


@njit(cache=True)
def _enc_finish(low, cache, csize, pos, out):
    """Flush; returns (length including the dropped byte 0, status).

    ``low`` is rounded up to a multiple of 2**16, which stays below ``low + range`` since
    ``range >= 2**24``: the final 2**16-aligned block then lies wholly inside the interval, so the
    stream is prefix-free and the decoder's zero padding reproduces exactly this value.
    """
    low = (low + _FLUSH_ADD) & ~_FLUSH_ADD
    for _ in range(3):
        low, cache, csize, pos = _shift_low(low, cache, csize, out, pos)
    if pos > out.size:
        return pos, ST_OUTPUT_FULL
    if out[0] != 0:
        return pos, ST_BAD_HEAD
    return pos, ST_OK


@njit(cache=True)
def _bit_length_m1(w):
    e = 0
    while (w >> (e + 1)) != 0:
        e += 1
    return e


@njit(cache=True)
def _dec_raw_bits(code, rng, pos, data, e):
    """Decode ``e`` raw bits; returns (code, rng, pos, 2**e + bits, ok)."""
    nd = data.size
    w = 1
    rem = e
    while rem > 0:
        k = rem if rem < RC_RAW_CHUNK else RC_RAW_CHUNK
        rem -= k
        rng >>= k
        q = code // rng
        if q >= (1 << k):
            return code, rng, pos, 0, False
        code -= q * rng
        w = (w << k) | q
        while rng < RC_TOP:
            b = np.int64(data[pos]) if pos < nd else 0
            pos += 1
            code = ((code << 8) | b) & _MASK32
            rng <<= 8
    return code, rng, pos, w, True


@njit(cache=True)
def _dec_init(data):
    nd = data.size
    code = 0
    for i in range(4):
        b = np.int64(data[i]) if i < nd else 0
        code = (code << 8) | b
    return code


@njit(cache=True)
def _res_bucket(a):
    # min(bit_length(a), 3) for a >= 0; written out because it runs once per value.
    if a < 2:
        return a
    if a < 4:
        return 2
    return 3


# ----------------------------------------------------------------------------- ints
@njit(cache=True, nogil=True)
def _encode_ints(values, contexts, n_cols, freq, tot, out):
    """Encode int64 ``values`` (1-D, C order); returns (length incl. byte 0, status).

    Contexts: ``contexts[i]`` when ``n_cols == 0``; otherwise ``values`` is a flattened (M, n_cols)
    residual matrix and the context is computed from the coefficient index and the previous value.
    ``freq``/``tot``: main rows (width 17) for contexts 0..C-1 at base 17c, then exponent rows
    (width 63) at base 17C + 63c with totals at C + c; C = ``tot.size // 2``.
    """
    n_ctx = tot.size // 2
    exp_base0 = n_ctx * INT_MAIN_SYMBOLS
    low = 0
    rng = RC_INIT_RANGE
    cache = 0
    csize = 1
    pos = 0
    k = 0
    prev = 0
    for i in range(values.size):
        v = values[i]
        if n_cols == 0:
            c = np.int64(contexts[i])
        else:
            kc = k if k < RES_K_CLASSES else RES_K_CLASSES - 1
            if k == 0:
                c = 0
            else:
                a = prev if prev >= 0 else -prev
                c = kc * RES_BUCKETS + _res_bucket(a)
            prev = v
            k += 1
            if k == n_cols:
                k = 0
        u = 2 * v if v >= 0 else -2 * v - 1
        s = u if u < INT_LITERALS else INT_ESCAPE
        # --- main model symbol (hot path)
        base = c * INT_MAIN_SYMBOLS
        cum = 0
        for j in range(base, base + s):
            cum += freq[j]
        f = freq[base + s]
        t = tot[c]
        r = _udiv(rng, t)
        low += r * cum
        rng = r * f
        while rng < RC_TOP:
            rng <<= 8
            low, cache, csize, pos = _shift_low(low, cache, csize, out, pos)
        freq[base + s] = f + MODEL_INC
        t += MODEL_INC
        if t > MODEL_LIMIT:
            t = _halve(freq, base, INT_MAIN_SYMBOLS)
        tot[c] = t
        if s == INT_ESCAPE:
            # --- escape: exponent symbol, then raw bits
            w = u - (INT_LITERALS - 1)
            e = _bit_length_m1(w)
            base = exp_base0 + c * INT_EXP_SYMBOLS
            ti = n_ctx + c
            cum = 0
            for j in range(base, base + e):
                cum += freq[j]
            f = freq[base + e]
            t = tot[ti]
            r = _udiv(rng, t)
            low += r * cum
            rng = r * f
            while rng < RC_TOP:
                rng <<= 8
                low, cache, csize, pos = _shift_low(low, cache, csize, out, pos)
            freq[base + e] = f + MODEL_INC
            t += MODEL_INC
            if t > MODEL_LIMIT:
                t = _halve(freq, base, INT_EXP_SYMBOLS)
            tot[ti] = t
            low, rng, cache, csize, pos = _enc_raw_bits(low, rng, cache, csize, pos, out, w, e)
    return _enc_finish(low, cache, csize, pos, out)


@njit(cache=True, nogil=True)
def _decode_ints(data, contexts, n_cols, freq, tot, out):
    """Decode ``out.size`` int64 values; returns (status, index of the failing value or n).

    Same context rule and model layout as :func:`_encode_ints`.
    """
    n_ctx = tot.size // 2
    exp_base0 = n_ctx * INT_MAIN_SYMBOLS
    nd = data.size
    limit = nd + RC_FLUSH_SLACK
    code = _dec_init(data)
    rng = RC_INIT_RANGE
    pos = 4
    k = 0
    prev = 0
    for i in range(out.size):
        if n_cols == 0:
            c = np.int64(contexts[i])
        else:
            kc = k if k < RES_K_CLASSES else RES_K_CLASSES - 1
            if k == 0:
                c = 0
            else:
                a = prev if prev >= 0 else -prev
                c = kc * RES_BUCKETS + _res_bucket(a)
            k += 1
            if k == n_cols:
                k = 0
        # --- main model symbol (hot path)
        base = c * INT_MAIN_SYMBOLS
        t = tot[c]
        r = _udiv(rng, t)
        q = _udiv(code, r)
        if q >= t:
            return ST_BAD_SYMBOL, i
        # Terminates: q < t == sum of the row and every count is >= 1.
        j = base
        cum = 0
        f = freq[j]
        while cum + f <= q:
            cum += f
            j += 1
            f = freq[j]
        code -= r * cum
        rng = r * f
        while rng < RC_TOP:
            b = np.int64(data[pos]) if pos < nd else 0
            pos += 1
            code = ((code << 8) | b) & _MASK32
            rng <<= 8
        freq[j] = f + MODEL_INC
        t += MODEL_INC
        if t > MODEL_LIMIT:
            t = _halve(freq, base, INT_MAIN_SYMBOLS)
        tot[c] = t
        s = j - base
        if s < INT_ESCAPE:
            v = (s >> 1) ^ -(s & 1)
        else:
            # --- escape: exponent symbol, then raw bits
            base = exp_base0 + c * INT_EXP_SYMBOLS
            ti = n_ctx + c
            t = tot[ti]
            r = _udiv(rng, t)
            q = _udiv(code, r)
            if q >= t:
                return ST_BAD_SYMBOL, i
            j = base
            cum = 0
            f = freq[j]
            while cum + f <= q:
                cum += f
                j += 1
                f = freq[j]
            code -= r * cum
            rng = r * f
            while rng < RC_TOP:
                b = np.int64(data[pos]) if pos < nd else 0
                pos += 1
                code = ((code << 8) | b) & _MASK32
                rng <<= 8
            freq[j] = f + MODEL_INC
            t += MODEL_INC
            if t > MODEL_LIMIT:
                t = _halve(freq, base, INT_EXP_SYMBOLS)
            tot[ti] = t
            code, rng, pos, w, ok = _dec_raw_bits(code, rng, pos, data, j - base)
            if not ok:
                return ST_BAD_RAW, i
            if w > _MAX_W:
                return ST_BAD_VALUE, i
            u = w + (INT_LITERALS - 1)
            v = (u >> 1) ^ -(u & 1)
        if pos > limit:
            return ST_TRUNCATED, i
        out[i] = v
        prev = v
    # A canonical stream leaves the decoder exactly RC_FLUSH_SLACK bytes past the end with the
    # code offset below the flush alignment; anything else was not written by the encoder.
    if pos != limit or code > _FLUSH_ADD:
        return ST_BAD_END, out.size
    return ST_OK, out.size


# ----------------------------------------------------------------------------- symbol strings
@njit(cache=True, nogil=True)
def _encode_symbols(symbols, alphabet, order, freq, tot, out):
    """Encode uint8 ``symbols``; model row of context x at base ``x * alphabet``.

    Context: the previous ``order`` symbols as base-``alphabet`` digits, the last one lowest
    (order 2: ``p2 * alphabet + p1``; symbols before the start count as 0).
    """
    low = 0
    rng = RC_INIT_RANGE
    cache = 0
    csize = 1
    pos = 0
    top = np.int64(alphabet) ** max(order - 1, 0)
    c = 0
    p1 = 0
    for i in range(symbols.size):
        s = np.int64(symbols[i])
        base = c * alphabet
        cum = 0
        for j in range(base, base + s):
            cum += freq[j]
        f = freq[base + s]
        t = tot[c]
        r = _udiv(rng, t)
        low += r * cum
        rng = r * f
        while rng < RC_TOP:
            rng <<= 8
            low, cache, csize, pos = _shift_low(low, cache, csize, out, pos)
        freq[base + s] = f + MODEL_INC
        t += MODEL_INC
        if t > MODEL_LIMIT:
            t = _halve(freq, base, alphabet)
        tot[c] = t
        # Orders 1 and 2 (the common ones) from the last two symbols; above, the symbol
        # ``order`` places back leaves the context.
        if order == 1:
            c = s
        elif order == 2:
            c = p1 * alphabet + s
        elif order > 2:
            c = (c - (np.int64(symbols[i - order]) * top if i >= order else 0)) * alphabet + s
        p1 = s
    return _enc_finish(low, cache, csize, pos, out)


@njit(cache=True, nogil=True)
def _decode_symbols(data, alphabet, order, freq, tot, out):
    """Decode ``out.size`` uint8 symbols; returns (status, index of the failing symbol or n)."""
    nd = data.size
    limit = nd + RC_FLUSH_SLACK
    code = _dec_init(data)
    rng = RC_INIT_RANGE
    pos = 4
    top = np.int64(alphabet) ** max(order - 1, 0)
    c = 0
    p1 = 0
    for i in range(out.size):
        base = c * alphabet
        t = tot[c]
        r = _udiv(rng, t)
        q = _udiv(code, r)
        if q >= t:
            return ST_BAD_SYMBOL, i
        j = base
        cum = 0
        f = freq[j]
        while cum + f <= q:
            cum += f
            j += 1
            f = freq[j]
        code -= r * cum
        rng = r * f
        while rng < RC_TOP:
            b = np.int64(data[pos]) if pos < nd else 0
            pos += 1
            code = ((code << 8) | b) & _MASK32
            rng <<= 8
        freq[j] = f + MODEL_INC
        t += MODEL_INC
        if t > MODEL_LIMIT:
            t = _halve(freq, base, alphabet)
        tot[c] = t
        if pos > limit:
            return ST_TRUNCATED, i
        s = j - base
        out[i] = s
        if order == 1:  # as in the encoder
            c = s
        elif order == 2:
            c = p1 * alphabet + s
        elif order > 2:
            c = (c - (np.int64(out[i - order]) * top if i >= order else 0)) * alphabet + s
        p1 = s
    if pos != limit or code > _FLUSH_ADD:
        return ST_BAD_END, out.size
    return ST_OK, out.size
