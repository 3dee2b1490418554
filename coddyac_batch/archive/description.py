"""The archive's description of its input: the group attribute ``coddyac_source``
(FORMAT.md section 11), its uniform time lists stored compactly."""

from __future__ import annotations

import math

import numpy as np

from coddyac_batch.archive.format import DESCRIPTION_KEY, DESCRIPTION_TIME_LISTS
from coddyac_batch.errors import FormatError


def compact_description(description: dict) -> dict:
    """``description`` as the attribute stores it: a uniform list of frame times (for every
    frame: long sequences have many) as {"start", "step", "count"}, the list itself otherwise."""
    out = dict(description)
    for key in DESCRIPTION_TIME_LISTS:
        times = out.get(key)
        if isinstance(times, list) and len(times) > 2:
            start, step = float(times[0]), float(times[1]) - float(times[0])
            uniform = np.arange(len(times)) * step + start
            if step > 0 and np.allclose(times, uniform, rtol=0, atol=1e-9 * max(1.0, abs(step))):
                out[key] = {"start": start, "step": step, "count": len(times)}
    return out


def read_description(root, group) -> dict | None:
    """The ``coddyac_source`` attribute with its time lists expanded, or None when absent."""
    raw = group.attrs.get(DESCRIPTION_KEY)
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise FormatError(f"{root}: attribute '{DESCRIPTION_KEY}' must be a JSON object")
    description = dict(raw)
    for key in DESCRIPTION_TIME_LISTS:
        value = description.get(key)
        if isinstance(value, dict):
            try:
                start, step, count = float(value["start"]), float(value["step"]), int(value["count"])
            except (KeyError, TypeError, ValueError):
                raise FormatError(f"{root}: attribute '{DESCRIPTION_KEY}.{key}' must be a list or "
                                  "{start, step, count}") from None
            if not (math.isfinite(start) and math.isfinite(step) and 0 <= count <= 1 << 31):
                raise FormatError(f"{root}: attribute '{DESCRIPTION_KEY}.{key}' holds a bad start, step or count")
            description[key] = (np.arange(count) * step + start).tolist()
        elif value is not None and not (isinstance(value, list) and
                                        all(isinstance(t, (int, float)) and not isinstance(t, bool) for t in value)):
            raise FormatError(f"{root}: attribute '{DESCRIPTION_KEY}.{key}' must be a list of numbers")
    return description
