"""Hypothesis strategies of fuzz inputs: raw bytes, and valid seeds (:mod:`fuzz.corpus`) with a
few mutations of the kinds libFuzzer makes (bit flips, truncation, inserted, deleted, duplicated
and overwritten bytes, boundary values, splices of two seeds)."""

from __future__ import annotations

from hypothesis import strategies as st

from .corpus import seeds

#: Byte values that sit on the edges of varints, counts and sign bits.
INTERESTING_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF)


def _position(draw, data: bytearray, end: bool = False) -> int:
    return draw(st.integers(0, len(data) if end else max(len(data) - 1, 0)))


def _flip_bit(draw, data, pool):
    if data:
        data[_position(draw, data)] ^= 1 << draw(st.integers(0, 7))
    return data


def _truncate(draw, data, pool):
    return data[:_position(draw, data, end=True)]


def _insert(draw, data, pool):
    at = _position(draw, data, end=True)
    return data[:at] + draw(st.binary(min_size=1, max_size=16)) + data[at:]


def _delete(draw, data, pool):
    at = _position(draw, data)
    return data[:at] + data[at + draw(st.integers(1, 16)):]


def _duplicate(draw, data, pool):
    at = _position(draw, data)
    return data[:at] + data[at:at + draw(st.integers(1, 32))] + data[at:]


def _overwrite(draw, data, pool):
    at = _position(draw, data)
    patch = draw(st.binary(min_size=1, max_size=8))
    return data[:at] + patch + data[at + len(patch):]


def _boundary_byte(draw, data, pool):
    if data:
        data[_position(draw, data)] = draw(st.sampled_from(INTERESTING_BYTES))
    return data


def _splice(draw, data, pool):
    """This input's start, another seed's end (also: a seed's parameters, another's stream)."""
    other = draw(st.sampled_from(pool))
    return data[:_position(draw, data, end=True)] + other[draw(st.integers(0, len(other))):]


def _garbage_tail(draw, data, pool):
    """The parameters of a seed (its first bytes) with random bytes as the stream."""
    return data[:draw(st.integers(0, min(8, len(data))))] + draw(st.binary(max_size=256))


MUTATIONS = (_flip_bit, _truncate, _insert, _delete, _duplicate, _overwrite, _boundary_byte, _splice,
             _garbage_tail)


@st.composite
def mutated(draw, pool: tuple[bytes, ...], max_mutations: int = 4) -> bytes:
    """A seed of ``pool`` with 1 to ``max_mutations`` mutations."""
    data = bytearray(draw(st.sampled_from(pool)))
    for _ in range(draw(st.integers(1, max_mutations))):
        data = bytearray(draw(st.sampled_from(MUTATIONS))(draw, data, pool))
    return bytes(data)


def fuzz_inputs(target: str, max_raw: int = 512) -> st.SearchStrategy[bytes]:
    """Inputs for a target: mostly mutated seeds, sometimes raw bytes or an unchanged seed."""
    def build():  # at the first draw, not at test collection: the seeds read the golden archives
        pool = seeds(target)
        return st.one_of(mutated(pool), st.binary(max_size=max_raw), st.sampled_from(pool))

    return st.deferred(build)
