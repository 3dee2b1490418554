"""Slow pure-Python reference of the entropy streams (byte-identical to the numba kernels).

Written for clarity, one object per concept of ``docs/format/entropy.md``: the range encoder and
decoder, the adaptive frequency model, the integer binarisation and the context rules.  The tests
compare it with the kernels byte for byte (encoders) and status for status (decoders); it is not
meant for real data (tens of microseconds per symbol).

Decoders return ``(status, index, values)`` with the status codes of ``_kernels`` so that the
two can be compared on corrupt input too; ``index`` is the value at which decoding stopped.
"""

from __future__ import annotations

import numpy as np

from coddyac_batch.entropy._constants import (
    INT_ESCAPE,
    INT_EXP_SYMBOLS,
    INT_LITERALS,
    INT_MAIN_SYMBOLS,
    INT_MAX_ZIGZAG,
    MODEL_INC,
    MODEL_INIT,
    MODEL_LIMIT,
    RC_FLUSH_ALIGN_BITS,
    RC_FLUSH_SLACK,
    RC_INIT_RANGE,
    RC_RAW_CHUNK,
    RC_TOP,
    RES_BUCKETS,
    RES_CONTEXTS,
    RES_K_CLASSES,
    ST_BAD_END,
    ST_BAD_RAW,
    ST_BAD_SYMBOL,
    ST_BAD_VALUE,
    ST_OK,
    ST_TRUNCATED,
)


class _Stop(Exception):
    """Decoding stopped with a kernel status code."""

    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


# ----------------------------------------------------------------------------- model
class FrequencyModel:
    """Adaptive frequency table: counts start at INIT, +INC per use, halved past LIMIT."""

    def __init__(self, nsym: int):
        self.freq = [MODEL_INIT] * nsym
        self.total = MODEL_INIT * nsym

    def interval(self, s: int) -> tuple[int, int, int]:
        """(cumulative count below s, count of s, total)."""
        return sum(self.freq[:s]), self.freq[s], self.total

    def update(self, s: int) -> None:
        self.freq[s] += MODEL_INC
        self.total += MODEL_INC
        if self.total > MODEL_LIMIT:
            self.freq = [(c + 1) >> 1 for c in self.freq]
            self.total = sum(self.freq)


# ----------------------------------------------------------------------------- range coder
class RangeEncoder:
    """32-bit range, 33-bit low, carry through a pending byte and a run of 0xFF (LZMA style)."""

    def __init__(self):
        self.low = 0
        self.range = RC_INIT_RANGE
        self.cache = 0
        self.cache_size = 1
        self.out = bytearray()

    def _shift_low(self) -> None:
        if self.low < 0xFF000000 or self.low > 0xFFFFFFFF:
            carry = self.low >> 32
            b = self.cache
            while True:
                self.out.append((b + carry) & 0xFF)
                b = 0xFF
                self.cache_size -= 1
                if self.cache_size == 0:
                    break
            self.cache = (self.low >> 24) & 0xFF
        self.cache_size += 1
        self.low = (self.low & 0xFFFFFF) << 8

    def _normalize(self) -> None:
        while self.range < RC_TOP:
            self.range <<= 8
            self._shift_low()

    def encode(self, cum: int, freq: int, total: int) -> None:
        r = self.range // total
        self.low += r * cum
        self.range = r * freq
        self._normalize()

    def encode_symbol(self, model: FrequencyModel, s: int) -> None:
        self.encode(*model.interval(s))
        model.update(s)

    def encode_raw(self, bits: int, k: int) -> None:
        self.range >>= k
        self.low += bits * self.range
        self._normalize()

    def finish(self) -> bytes:
        add = (1 << RC_FLUSH_ALIGN_BITS) - 1
        self.low = (self.low + add) & ~add
        for _ in range(3):
            self._shift_low()
        assert self.out[0] == 0
        return bytes(self.out[1:])


class RangeDecoder:
    """Mirror of :class:`RangeEncoder`; reads zero bytes past the end of the data."""

    def __init__(self, data: bytes):
        self.data = bytes(data)
        self.pos = 0
        self.range = RC_INIT_RANGE
        self.code = 0
        for _ in range(4):
            self.code = (self.code << 8) | self._byte()

    def _byte(self) -> int:
        b = self.data[self.pos] if self.pos < len(self.data) else 0
        self.pos += 1
        return b

    def _normalize(self) -> None:
        while self.range < RC_TOP:
            self.code = ((self.code << 8) | self._byte()) & 0xFFFFFFFF
            self.range <<= 8

    def decode_symbol(self, model: FrequencyModel) -> int:
        total = model.total
        r = self.range // total
        q = self.code // r
        if q >= total:
            raise _Stop(ST_BAD_SYMBOL)
        s, cum = 0, 0
        while cum + model.freq[s] <= q:
            cum += model.freq[s]
            s += 1
        self.code -= r * cum
        self.range = r * model.freq[s]
        self._normalize()
        model.update(s)
        return s

    def decode_raw(self, k: int) -> int:
        self.range >>= k
        q = self.code // self.range
        if q >= 1 << k:
            raise _Stop(ST_BAD_RAW)
        self.code -= q * self.range
        self._normalize()
        return q

    def check_progress(self) -> None:
        if self.pos > len(self.data) + RC_FLUSH_SLACK:
            raise _Stop(ST_TRUNCATED)

    def check_end(self) -> None:
        if (
            self.pos != len(self.data) + RC_FLUSH_SLACK
            or self.code >= 1 << RC_FLUSH_ALIGN_BITS
        ):
            raise _Stop(ST_BAD_END)


# ----------------------------------------------------------------------------- integers
def zigzag(v: int) -> int:
    return 2 * v if v >= 0 else -2 * v - 1


def unzigzag(u: int) -> int:
    return u >> 1 if u % 2 == 0 else -((u + 1) >> 1)


class IntContext:
    """Models of one integer context: main (literals + escape) and exponent."""

    def __init__(self):
        self.main = FrequencyModel(INT_MAIN_SYMBOLS)
        self.exp = FrequencyModel(INT_EXP_SYMBOLS)


def encode_int(enc: RangeEncoder, ctx: IntContext, v: int) -> None:
    u = zigzag(v)
    if u < INT_LITERALS:
        enc.encode_symbol(ctx.main, u)
        return
    enc.encode_symbol(ctx.main, INT_ESCAPE)
    w = u - (INT_LITERALS - 1)  # >= 1
    e = w.bit_length() - 1
    enc.encode_symbol(ctx.exp, e)
    rem = e
    while rem > 0:
        k = min(rem, RC_RAW_CHUNK)
        rem -= k
        enc.encode_raw((w >> rem) & ((1 << k) - 1), k)


def decode_int(dec: RangeDecoder, ctx: IntContext) -> int:
    s = dec.decode_symbol(ctx.main)
    if s < INT_ESCAPE:
        return unzigzag(s)
    e = dec.decode_symbol(ctx.exp)
    w = 1
    rem = e
    while rem > 0:
        k = min(rem, RC_RAW_CHUNK)
        rem -= k
        w = (w << k) | dec.decode_raw(k)
    u = w + (INT_LITERALS - 1)
    if u > INT_MAX_ZIGZAG:
        raise _Stop(ST_BAD_VALUE)
    return unzigzag(u)


def residual_context(k: int, prev: int) -> int:
    """Context of element [m, k] given prev = residuals[m, k-1] (ignored for k = 0)."""
    kc = min(k, RES_K_CLASSES - 1)
    b = 0 if k == 0 else min(abs(prev).bit_length(), RES_BUCKETS - 1)
    return kc * RES_BUCKETS + b


def _decode_loop(data: bytes, n: int, decode_one):
    values = []
    if n == 0:
        return (ST_OK if len(data) == 0 else ST_BAD_END), 0, values
    dec = RangeDecoder(data)
    try:
        for i in range(n):
            v = decode_one(dec, i, values)
            dec.check_progress()
            values.append(v)
        dec.check_end()
    except _Stop as stop:
        return stop.status, len(values), values
    return ST_OK, n, values


def encode_ints(values, contexts, n_contexts: int) -> bytes:
    values = [int(v) for v in values]
    contexts = [int(c) for c in contexts]
    if not values:
        return b""
    models = [IntContext() for _ in range(n_contexts)]
    enc = RangeEncoder()
    for v, c in zip(values, contexts):
        encode_int(enc, models[c], v)
    return enc.finish()


def decode_ints(data: bytes, contexts, n_contexts: int):
    contexts = [int(c) for c in contexts]
    models = [IntContext() for _ in range(n_contexts)]
    def one(dec, i, vals):
        return decode_int(dec, models[contexts[i]])

    st, idx, vals = _decode_loop(data, len(contexts), one)
    return st, idx, np.array(vals, dtype=np.int64)


def encode_residual_matrix(residuals) -> bytes:
    rows = [[int(x) for x in row] for row in np.asarray(residuals)]
    if not rows or not rows[0]:
        return b""
    models = [IntContext() for _ in range(RES_CONTEXTS)]
    enc = RangeEncoder()
    for row in rows:
        for k, v in enumerate(row):
            encode_int(enc, models[residual_context(k, row[k - 1] if k else 0)], v)
    return enc.finish()


def decode_residual_matrix(data: bytes, M: int, N: int):
    models = [IntContext() for _ in range(RES_CONTEXTS)]

    def one(dec, i, vals):
        k = i % N
        return decode_int(dec, models[residual_context(k, vals[i - 1] if k else 0)])

    st, idx, vals = _decode_loop(data, M * N, one)
    return st, idx, np.array(vals, dtype=np.int64)


# ----------------------------------------------------------------------------- symbol strings
def symbol_context(history, alphabet_size: int, order: int) -> int:
    """``history``: the previous ``order`` symbols, the last one first (0 before the start)."""
    return sum(history[j] * alphabet_size ** j for j in range(order))


def _push(history: list, s: int) -> None:
    """Make ``s`` the last symbol of ``history`` (which keeps its length)."""
    if history:
        history.insert(0, s)
        history.pop()


def encode_symbols(symbols, alphabet_size: int, order: int) -> bytes:
    symbols = [int(s) for s in symbols]
    if not symbols:
        return b""
    models = {}
    enc = RangeEncoder()
    history = [0] * order
    for s in symbols:
        c = symbol_context(history, alphabet_size, order)
        model = models.setdefault(c, FrequencyModel(alphabet_size))
        enc.encode_symbol(model, s)
        _push(history, s)
    return enc.finish()


def decode_symbols(data: bytes, n: int, alphabet_size: int, order: int):
    models = {}
    history = [0] * order  # the last symbol first

    def one(dec, i, vals):
        c = symbol_context(history, alphabet_size, order)
        s = dec.decode_symbol(models.setdefault(c, FrequencyModel(alphabet_size)))
        _push(history, s)
        return s

    st, idx, vals = _decode_loop(data, n, one)
    return st, idx, np.array(vals, dtype=np.uint8)
