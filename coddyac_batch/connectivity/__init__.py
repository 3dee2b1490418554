"""Connectivity stage: EdgeBreaker coding of any triangle soup, and the vertex-order stream.

Public API
----------
encode_connectivity(faces, n_vertices) -> ConnectivityEncoding
decode_connectivity(stream, format_version=None) -> DecodedConnectivity
restore_faces(decoded, decoded_to_original) -> (T, 3) int64
traverse(faces, n_vertices) -> (DecodedConnectivity, decoded_to_original)
encode_vertex_order(decoded_to_original, n_original) -> bytes
decode_vertex_order(data, decoded, n_original, complete=True, format_version=None) -> (V',) int64
traversal_numbering(decoded_to_original, n_original) -> (V,) int64 (--any-order's numbering)

Byte format: ``docs/format/connectivity.md`` (format version 1).
"""

from coddyac_batch.connectivity.codec import (
    ConnectivityEncoding,
    clers_string,
    decode_connectivity,
    encode_connectivity,
    restore_faces,
)
from coddyac_batch.connectivity.traversal import DecodedConnectivity, traverse
from coddyac_batch.connectivity.vertex_order import decode_vertex_order, encode_vertex_order, traversal_numbering

__all__ = [
    "ConnectivityEncoding",
    "DecodedConnectivity",
    "encode_connectivity",
    "decode_connectivity",
    "restore_faces",
    "traverse",
    "encode_vertex_order",
    "decode_vertex_order",
    "traversal_numbering",
    "clers_string",
]
