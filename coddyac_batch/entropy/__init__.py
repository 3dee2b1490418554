"""Entropy-coding stage: adaptive multi-context range coder (numba).

Public API
----------
encode_ints / decode_ints
    Signed 64-bit integers with caller-supplied contexts.
encode_residual_matrix / decode_residual_matrix
    (M, N) matrix of quantised PCA-coefficient residuals, contexts from coefficient index and the
    magnitude of the previous coefficient of the same vertex.
encode_symbols / decode_symbols
    Byte-valued symbol strings (EdgeBreaker CLERS) with an order-0 to 6 adaptive model;
    encode_symbols_shortest keeps the order that codes shortest.
INTS_PER_BYTE / SYMBOLS_PER_BYTE
    The most values a stream byte may hold: the decoders refuse more before allocating.

Byte format: ``docs/format/entropy.md`` (format version 1).
"""

from coddyac_batch.entropy.coder import (
    INTS_PER_BYTE,
    SYMBOLS_PER_BYTE,
    decode_ints,
    decode_residual_matrix,
    decode_symbols,
    encode_ints,
    encode_residual_matrix,
    encode_symbols,
    encode_symbols_shortest,
)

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
