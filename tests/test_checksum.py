"""CRC32C of small payloads computed here (coddyac_batch.common.checksum) against the crc32c
package, which computes the large ones: the same value for every length and content."""

import crc32c as package
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from coddyac_batch.common.checksum import SMALL_PAYLOAD, crc32c


@given(st.binary(max_size=300))
def test_small_payloads_match_the_package(data):
    assert crc32c(data) == package.crc32c(data)


def test_known_value_and_every_side_of_the_threshold():
    assert crc32c(b"123456789") == 0xE3069283  # the CRC32C check value
    rng = np.random.default_rng(0)
    for n in (0, 1, SMALL_PAYLOAD - 1, SMALL_PAYLOAD, SMALL_PAYLOAD + 1, 5 * SMALL_PAYLOAD):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert crc32c(data) == package.crc32c(data)
        assert crc32c(memoryview(data)) == crc32c(bytearray(data)) == package.crc32c(data)


def test_a_numpy_payload_is_checksummed_by_its_bytes():
    words = np.arange(100, dtype="<u4")
    assert crc32c(words) == package.crc32c(words.tobytes())
