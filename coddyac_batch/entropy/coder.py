"""Public wrappers of the adaptive range coder.

Each function validates its arguments (``ValueError`` naming the shape or dtype), allocates the
models and the output, makes exactly one kernel call for the whole stream, and turns the kernel's
status code into :class:`coddyac_batch.errors.CorruptArchiveError`.  Stream format:
``docs/format/entropy.md``.
"""

from __future__ import annotations

import numpy as np

from coddyac_batch.common.kernels import Kernels
from coddyac_batch.entropy._constants import (
    INT_EXP_SYMBOLS,
    INT_MAIN_SYMBOLS,
    INT_MAX_ABS,
    INT_MAX_CONTEXTS,
    MODEL_INIT,
    RES_CONTEXTS,
    ST_BAD_END,
    ST_BAD_RAW,
    ST_BAD_SYMBOL,
    ST_BAD_VALUE,
    ST_OK,
    ST_OUTPUT_FULL,
    ST_TRUNCATED,
    SYM_MAX_ALPHABET,
    SYM_MAX_MODEL,
    SYM_MAX_ORDER,
)
from coddyac_batch.errors import CorruptArchiveError

K = Kernels("coddyac_batch.entropy._kernels")

__all__ = [
    "INTS_PER_BYTE",
    "SYMBOLS_PER_BYTE",
    "encode_ints",
    "decode_ints",
    "encode_residual_matrix",
    "decode_residual_matrix",
    "encode_symbols",
    "encode_symbols_shortest",
    "decode_symbols",
]

_NO_CONTEXTS = np.zeros(0, dtype=np.int32)

_DECODE_MESSAGES = {
    ST_TRUNCATED: "stream truncated (decoder read past the end of the data)",
    ST_BAD_SYMBOL: "code value outside every symbol of the model (impossible symbol)",
    ST_BAD_RAW: "raw-bits chunk out of range",
    ST_BAD_VALUE: "escaped value out of range (|v| > 2**62 - 1)",
    ST_BAD_END: "stream does not end with the canonical flush (trailing or missing bytes)",
}


# ----------------------------------------------------------------------------- helpers
def _int_arg(x, name: str, lo: int, hi: int) -> int:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
        raise ValueError(f"{name} must be an int, got {type(x).__name__}")
    x = int(x)
    if not lo <= x <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {x}")
    return x


def _as_bytes(data, what: str) -> np.ndarray:
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8 or data.ndim != 1:
            raise ValueError(
                f"{what}: data must be bytes or a 1-D uint8 array, got {data.dtype} "
                f"array of shape {data.shape}"
            )
        return np.ascontiguousarray(data)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ValueError(f"{what}: data must be bytes, got {type(data).__name__}")
    return np.frombuffer(bytes(data), dtype=np.uint8)


def _check_int_values(values, name: str, ndim: int) -> np.ndarray:
    a = np.asarray(values)
    if a.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-D integer array, got shape {a.shape}")
    if a.dtype.kind not in "iu":
        raise ValueError(f"{name} must have an integer dtype, got {a.dtype} (shape {a.shape})")
    if a.size:
        if a.dtype.kind == "u":
            if a.dtype.itemsize >= 8 and int(a.max()) > INT_MAX_ABS:
                raise ValueError(
                    f"{name} (shape {a.shape}, {a.dtype}) holds a value above 2**62 - 1"
                )
        elif a.dtype.itemsize >= 8:
            lo, hi = int(a.min()), int(a.max())
            if lo < -INT_MAX_ABS or hi > INT_MAX_ABS:
                raise ValueError(
                    f"{name} (shape {a.shape}, {a.dtype}) holds a value with |v| > 2**62 - 1"
                )
    return np.ascontiguousarray(a, dtype=np.int64)


def _check_contexts(contexts, n_contexts) -> tuple[np.ndarray, int]:
    n_contexts = _int_arg(n_contexts, "n_contexts", 1, INT_MAX_CONTEXTS)
    c = np.asarray(contexts)
    if c.ndim != 1 or c.dtype.kind not in "iu":
        raise ValueError(
            f"contexts must be a 1-D integer (int32) array, got {c.dtype} array of shape {c.shape}"
        )
    if c.size and (int(c.min()) < 0 or int(c.max()) >= n_contexts):
        raise ValueError(
            f"contexts (shape {c.shape}) must lie in [0, n_contexts={n_contexts}), got values in "
            f"[{int(c.min())}, {int(c.max())}]"
        )
    return np.ascontiguousarray(c, dtype=np.int32), n_contexts


def _int_models(n_contexts: int):
    """Fresh flat models: main rows (17 wide) then exponent rows (63 wide); see ``_kernels``."""
    freq = np.full(n_contexts * (INT_MAIN_SYMBOLS + INT_EXP_SYMBOLS), MODEL_INIT, dtype=np.int32)
    tot = np.empty(2 * n_contexts, dtype=np.int32)
    tot[:n_contexts] = MODEL_INIT * INT_MAIN_SYMBOLS
    tot[n_contexts:] = MODEL_INIT * INT_EXP_SYMBOLS
    return freq, tot


def _sym_models(alphabet_size: int, order: int):
    n_ctx = alphabet_size**order
    freq = np.full(n_ctx * alphabet_size, MODEL_INIT, dtype=np.int32)
    tot = np.full(n_ctx, MODEL_INIT * alphabet_size, dtype=np.int32)
    return freq, tot


def _run_encoder(call, capacity: int) -> bytes:
    """Run an encoder kernel; rerun once with the exact size if the first guess was too small.

    ``call(out)`` must build fresh models each time (they are adapted in place).
    """
    out = np.empty(capacity + 1, dtype=np.uint8)
    pos, st = call(out)
    if st == ST_OUTPUT_FULL:
        out = np.empty(pos, dtype=np.uint8)
        pos, st = call(out)
    if st != ST_OK:  # pragma: no cover - internal invariant of the coder
        raise RuntimeError(f"range encoder internal error (status {st})")
    # Byte 0 is the carry slot above the first 32-bit window; it is always 0 and not stored.
    return out[1:pos].tobytes()


def _raise_decode(st: int, index: int, what: str, n: int) -> None:
    if st != ST_OK:
        msg = _DECODE_MESSAGES.get(st, f"unknown decoder status {st}")
        raise CorruptArchiveError(f"{what}: {msg} (at value {index} of {n})")


def _check_count(n: int, nbytes: int, per_byte: int, what: str) -> None:
    """Reject a count that no stream of ``nbytes`` bytes can hold, before allocating for it.

    Every model symbol leaves at most (LIMIT - (size - 1)) / LIMIT of the range, and a stream of
    L >= 2 bytes lets the range shrink by at most 2**(8 (L - 1)); so an integer stream holds at
    most 2836 (L - 1) values and a symbol stream (alphabet >= 2) about 45400 (L - 1) symbols.
    ``per_byte`` is a round bound above those.
    """
    if n > per_byte * nbytes:
        raise CorruptArchiveError(
            f"{what}: {nbytes} bytes cannot hold {n} values (stream truncated or count wrong)"
        )


#: Upper bounds of values per stream byte (see _check_count). Public: a caller that must build
#: per-value contexts checks its count against them before allocating those.
INTS_PER_BYTE = 4096
SYMBOLS_PER_BYTE = 65536


def _encode_capacity(n: int) -> int:
    # Enough for <= 16 bits per value, which covers residual-like data; heavier data is re-run.
    return 2 * n + 64


# ----------------------------------------------------------------------------- ints
def encode_ints(values, contexts, n_contexts) -> bytes:
    """Encode integers with caller-supplied contexts.

    Parameters
    ----------
    values : (n,) int64
        Any sign, ``|v| <= 2**62 - 1`` (other integer dtypes are converted).
    contexts : (n,) int32
        Context of each value, in ``[0, n_contexts)``; the decoder must be given the same array.
    n_contexts : int
        Number of contexts, ``1 <= n_contexts <= 2**20`` (each costs about 330 bytes of models).

    Returns
    -------
    bytes
        The range-coded stream (empty when ``n == 0``).
    """
    v = _check_int_values(values, "values", 1)
    c, n_contexts = _check_contexts(contexts, n_contexts)
    if c.shape != v.shape:
        raise ValueError(f"values shape {v.shape} and contexts shape {c.shape} differ")
    if v.size == 0:
        return b""

    def call(out):
        return K._encode_ints(v, c, 0, *_int_models(n_contexts), out)

    return _run_encoder(call, _encode_capacity(v.size))


def decode_ints(data, contexts, n_contexts) -> np.ndarray:
    """Decode a stream written by :func:`encode_ints`.

    Parameters
    ----------
    data : bytes
        The stream.
    contexts : (n,) int32
        The contexts given to the encoder; ``n = len(contexts)`` values are decoded.
    n_contexts : int
        As given to the encoder.

    Returns
    -------
    (n,) int64

    Raises
    ------
    CorruptArchiveError
        When ``data`` is not a stream the encoder can produce for these contexts.
    """
    buf = _as_bytes(data, "decode_ints")
    c, n_contexts = _check_contexts(contexts, n_contexts)
    if c.size == 0:
        if buf.size:
            raise CorruptArchiveError(f"int stream: {buf.size} bytes for 0 values")
        return np.empty(0, dtype=np.int64)
    _check_count(c.size, buf.size, INTS_PER_BYTE, "int stream")
    out = np.empty(c.size, dtype=np.int64)
    st, idx = K._decode_ints(buf, c, 0, *_int_models(n_contexts), out)
    _raise_decode(st, idx, "int stream", c.size)
    return out


# ----------------------------------------------------------------------------- residual matrix
def encode_residual_matrix(residuals) -> bytes:
    """Encode the (M, N) matrix of quantised PCA-coefficient residuals.

    Element ``[m, k]`` is coded, in row-major order, in context ``min(k, 15) * 4 + b`` where
    ``b = min(bit_length(|residuals[m, k-1]|), 3)`` (``b = 0`` for ``k = 0``).

    Parameters
    ----------
    residuals : (M, N) int64
        Coded vertices x PCA coefficients, ``|v| <= 2**62 - 1``.

    Returns
    -------
    bytes
        The range-coded stream (empty when ``M * N == 0``).
    """
    r = _check_int_values(residuals, "residuals", 2)
    if r.size == 0:
        return b""

    flat = r.reshape(-1)

    def call(out):
        return K._encode_ints(flat, _NO_CONTEXTS, r.shape[1], *_int_models(RES_CONTEXTS), out)

    return _run_encoder(call, _encode_capacity(r.size))


def decode_residual_matrix(data, M: int, N: int) -> np.ndarray:
    """Decode a stream written by :func:`encode_residual_matrix`.

    Parameters
    ----------
    data : bytes
    M, N : int
        Shape of the matrix that was encoded.

    Returns
    -------
    (M, N) int64

    Raises
    ------
    CorruptArchiveError
        When ``data`` is not a stream the encoder can produce for an (M, N) matrix.
    """
    buf = _as_bytes(data, "decode_residual_matrix")
    M = _int_arg(M, "M", 0, 2**62)
    N = _int_arg(N, "N", 0, 2**62)
    if M * N > 2**40:
        raise ValueError(f"matrix shape ({M}, {N}) is too large")
    if M * N == 0:
        if buf.size:
            raise CorruptArchiveError(f"residual stream: {buf.size} bytes for a ({M}, {N}) matrix")
        return np.empty((M, N), dtype=np.int64)
    _check_count(M * N, buf.size, INTS_PER_BYTE, f"residual stream ({M} x {N})")
    out = np.empty((M, N), dtype=np.int64)
    st, idx = K._decode_ints(buf, _NO_CONTEXTS, N, *_int_models(RES_CONTEXTS), out.reshape(-1))
    _raise_decode(st, idx, "residual stream", out.size)
    return out


# ----------------------------------------------------------------------------- symbols
def _check_sym_params(alphabet_size, order) -> tuple[int, int]:
    alphabet_size = _int_arg(alphabet_size, "alphabet_size", 1, SYM_MAX_ALPHABET)
    order = _int_arg(order, "order", 0, SYM_MAX_ORDER)
    if alphabet_size ** (order + 1) > SYM_MAX_MODEL:
        raise ValueError(f"order {order} with {alphabet_size} symbols needs "
                         f"{alphabet_size ** (order + 1)} model entries, more than {SYM_MAX_MODEL}")
    return alphabet_size, order


def encode_symbols(symbols, alphabet_size: int, order: int) -> bytes:
    """Encode a symbol string with an adaptive order-``order`` context model.

    Parameters
    ----------
    symbols : (n,) uint8
        Each ``< alphabet_size``.
    alphabet_size : int
        ``1 <= alphabet_size <= 256``.
    order : int
        0 to 6: the context is the previous ``order`` symbols (taken as 0 before the start).
        The models hold ``alphabet_size ** (order + 1)`` counts, at most 2**24 (64 MiB: order 2
        of 256 symbols, order 6 of 8).

    Returns
    -------
    bytes
        The range-coded stream (empty when ``n == 0``).
    """
    alphabet_size, order = _check_sym_params(alphabet_size, order)
    s = np.asarray(symbols)
    if s.ndim != 1 or s.dtype.kind not in "iu":
        raise ValueError(
            f"symbols must be a 1-D uint8 array, got {s.dtype} array of shape {s.shape}"
        )
    if s.size and (int(s.min()) < 0 or int(s.max()) >= alphabet_size):
        raise ValueError(
            f"symbols (shape {s.shape}) must lie in [0, alphabet_size={alphabet_size}), got values "
            f"in [{int(s.min())}, {int(s.max())}]"
        )
    s = np.ascontiguousarray(s, dtype=np.uint8)
    if s.size == 0:
        return b""

    def call(out):
        return K._encode_symbols(s, alphabet_size, order, *_sym_models(alphabet_size, order), out)

    return _run_encoder(call, _encode_capacity(s.size))


def encode_symbols_shortest(symbols, alphabet_size: int, orders=(0, 1, 2)) -> tuple[bytes, int]:
    """:func:`encode_symbols` with each context order of ``orders``: the shortest stream, and
    its order (ties: the first)."""
    best = None
    for order in orders:
        data = encode_symbols(symbols, alphabet_size, order)
        if best is None or len(data) < len(best[0]):
            best = (data, order)
    return best


def decode_symbols(data, n: int, alphabet_size: int, order: int) -> np.ndarray:
    """Decode a stream written by :func:`encode_symbols`.

    Parameters
    ----------
    data : bytes
    n : int
        Number of symbols to decode.
    alphabet_size, order : int
        As given to the encoder.

    Returns
    -------
    (n,) uint8

    Raises
    ------
    CorruptArchiveError
        When ``data`` is not a stream the encoder can produce for ``n`` symbols.
    """
    buf = _as_bytes(data, "decode_symbols")
    n = _int_arg(n, "n", 0, 2**40)
    alphabet_size, order = _check_sym_params(alphabet_size, order)
    if n == 0:
        if buf.size:
            raise CorruptArchiveError(f"symbol stream: {buf.size} bytes for 0 symbols")
        return np.empty(0, dtype=np.uint8)
    if alphabet_size >= 2:  # a 1-symbol alphabet costs nothing per symbol: no bound
        _check_count(n, buf.size, SYMBOLS_PER_BYTE, "symbol stream")
    out = np.empty(n, dtype=np.uint8)
    st, idx = K._decode_symbols(buf, alphabet_size, order, *_sym_models(alphabet_size, order), out)
    _raise_decode(st, idx, "symbol stream", n)
    return out
