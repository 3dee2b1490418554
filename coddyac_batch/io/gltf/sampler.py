"""glTF animation samplers: the clip's channels read from the file, sampled at frame times
(``STEP``, ``LINEAR`` with slerp for rotations, ``CUBICSPLINE``), and the frame times of a clip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coddyac_batch.io.gltf.document import (
    DEFAULT_FPS,
    FLOATS,
    FPS_SNAP,
    FPS_SNAP_UNITS,
    GRID_TOLERANCE,
    INTERPOLATIONS,
    MAX_FRAMES,
    MAX_KEY_FPS,
    NORMALIZED,
    PATH_COMPONENTS,
    Document,
    is_int,
    item_label,
)

# --------------------------------------------------------------------------------------------
# Animation samplers.


@dataclass(frozen=True)
class _Channel:
    """One animated property of one node: key times (K,) and key values (K, C), or (K, 3, C)
    (in-tangent, value, out-tangent) for a cubic spline."""

    node: int
    path: str
    interpolation: str
    times: np.ndarray
    values: np.ndarray

    def sample(self, t: np.ndarray, tolerance: float) -> np.ndarray:
        """The values (F, C) at times ``t`` (F,).

        A STEP sampler takes a time within ``tolerance`` (seconds) before a key for that key: a
        frame time meant to be on a key may fall a hair before the float32 key time.
        """
        if self.interpolation == "STEP":
            key = np.searchsorted(self.times, t + tolerance, side="right") - 1
            return self.values[np.clip(key, 0, len(self.times) - 1)]
        points = self.values[:, 1] if self.interpolation == "CUBICSPLINE" else self.values
        if len(self.times) == 1:
            return np.repeat(points, len(t), axis=0)
        key = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        interval = self.times[key + 1] - self.times[key]
        s = np.clip((t - self.times[key]) / interval, 0.0, 1.0)[:, None]
        if self.interpolation == "CUBICSPLINE":
            value = _hermite(points[key], self.values[key, 2], points[key + 1],
                             self.values[key + 1, 0], s, interval[:, None])
        elif self.path == "rotation":
            value = _slerp(points[key], points[key + 1], s)
        else:
            value = (1.0 - s) * points[key] + s * points[key + 1]
        if self.path == "rotation":
            value = value / np.maximum(np.linalg.norm(value, axis=1, keepdims=True), 1e-300)
        return value


def _hermite(p0, out_tangent, p1, in_tangent, s, interval):
    # The glTF cubic spline: tangents are per second, so they are scaled by the key interval.
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * p0 + interval * (s3 - 2 * s2 + s) * out_tangent
            + (-2 * s3 + 3 * s2) * p1 + interval * (s3 - s2) * in_tangent)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (n, 4) along the shorter arc."""
    q0 = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=1, keepdims=True)
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    sine = np.sin(angle)
    # Nearly equal quaternions: sin(angle) -> 0, and the linear blend is exact to rounding.
    close = sine < 1e-9
    safe = np.where(close, 1.0, sine)
    a = np.where(close, 1.0 - s, np.sin((1.0 - s) * angle) / safe)
    b = np.where(close, s, np.sin(s * angle) / safe)
    return a * q0 + b * q1


@dataclass(frozen=True)
class Clip:
    index: int
    name: str | None
    channels: list[_Channel]

    @property
    def label(self) -> str:
        return item_label("animations", self.index, self.name)

    def key_times(self) -> np.ndarray:
        return np.unique(np.concatenate([c.times for c in self.channels]))


def read_clip(doc: Document, index: int, target_counts: dict[int, int]) -> Clip:
    where = f"animations[{index}]"
    spec = doc.item("animations", index, where)
    name = spec.get("name") if isinstance(spec.get("name"), str) else None
    label = item_label("animations", index, name)
    samplers, channel_specs = spec.get("samplers"), spec.get("channels")
    if not isinstance(samplers, list) or not isinstance(channel_specs, list) or not channel_specs:
        raise doc.error(f"{label} must have a list of samplers and a non-empty list of channels")
    channels = []
    for c, channel in enumerate(channel_specs):
        at = f"{label}.channels[{c}]"
        if not isinstance(channel, dict) or not isinstance(channel.get("target"), dict):
            raise doc.error(f"{at} must be an object with a target")
        target = channel["target"]
        if "node" not in target:
            continue  # a channel for an extension (no node): nothing this reader animates
        node = target["node"]
        doc.item("nodes", node, f"{at}.target.node")
        path = target.get("path")
        if path not in ("translation", "rotation", "scale", "weights"):
            raise doc.error(f"{at}.target.path is {path!r}; expected translation, rotation, "
                            "scale or weights")
        if path != "weights" and "matrix" in doc.items("nodes")[node]:
            raise doc.error(f"{at} animates nodes[{node}], which has a matrix (glTF allows "
                            "animating TRS nodes only)")
        sampler_index = channel.get("sampler")
        if not is_int(sampler_index) or not 0 <= sampler_index < len(samplers) or not isinstance(
                samplers[sampler_index], dict):
            raise doc.error(f"{at}.sampler {sampler_index!r} is not one of the "
                            f"{len(samplers)} samplers")
        if path == "weights":
            components = target_counts.get(node, 0)
            if components == 0:
                raise doc.error(f"{at} animates the weights of nodes[{node}], whose mesh has no "
                                "morph targets")
        else:
            components = PATH_COMPONENTS[path]
        channels.append(_read_sampler(doc, samplers[sampler_index], f"{label}.samplers"
                                      f"[{sampler_index}]", node, path, components))
    if not channels:
        raise doc.error(f"{label} animates no node")
    return Clip(index, name, channels)


def _read_sampler(doc: Document, sampler: dict, where: str, node: int, path: str,
                  components: int) -> _Channel:
    interpolation = sampler.get("interpolation", "LINEAR")
    if interpolation not in INTERPOLATIONS:
        raise doc.error(f"{where}.interpolation is {interpolation!r}; expected "
                        f"{', '.join(INTERPOLATIONS)}")
    times = doc.accessor(sampler.get("input"), f"{where}.input", ("SCALAR",), FLOATS)[:, 0]
    if (np.diff(times) <= 0).any():
        key = int(np.argmax(np.diff(times) <= 0)) + 1
        raise doc.error(f"{where}.input: key times are not strictly increasing (key {key})")
    if path == "weights":
        values = doc.accessor(sampler.get("output"), f"{where}.output", ("SCALAR",),
                              FLOATS | NORMALIZED)
    else:
        allowed = FLOATS | NORMALIZED if path == "rotation" else FLOATS
        kind = "VEC4" if path == "rotation" else "VEC3"
        values = doc.accessor(sampler.get("output"), f"{where}.output", (kind,), allowed)
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    expected = len(times) * per_key * (components if path == "weights" else 1)
    if values.shape[0] != expected:
        raise doc.error(f"{where}: the output holds {values.shape[0]} elements, but "
                        f"{len(times)} {interpolation} keys of {path} need {expected}")
    shape = (len(times), 3, components) if per_key == 3 else (len(times), components)
    values = values.reshape(shape)
    if path == "rotation":
        points = values[:, 1] if per_key == 3 else values
        zero = np.linalg.norm(points, axis=-1) == 0
        if zero.any():
            raise doc.error(f"{where}.output: key {int(np.argmax(zero))} is the zero quaternion")
    return _Channel(node, path, interpolation, times, values)


# --------------------------------------------------------------------------------------------
# Sampling and evaluation.


def clip_fps(key_times: np.ndarray) -> float:
    """The rate of the uniform grid the key times lie on, or DEFAULT_FPS (see the module)."""
    if len(key_times) < 2:
        return DEFAULT_FPS
    span = key_times[-1] - key_times[0]
    # The smallest gap says how fine the grid is; the whole span gives its step precisely.
    steps = round(span / np.min(np.diff(key_times)))
    step = span / steps
    offsets = (key_times - key_times[0]) / step
    if np.max(np.abs(offsets - np.round(offsets))) > GRID_TOLERANCE or step * MAX_KEY_FPS < 1:
        return DEFAULT_FPS
    fps = 1.0 / step
    # Float32 key times give the rate to about 1e-7: 24.0000005 is 24, 12.5000011 is 12.5, but
    # 29.97003 (30000 / 1001) stays what it is.
    snapped = round(fps * FPS_SNAP_UNITS) / FPS_SNAP_UNITS
    return float(snapped) if abs(fps - snapped) <= FPS_SNAP * fps else float(fps)


def sample_times(doc: Document, clip: Clip, key_times: np.ndarray, fps: float) -> np.ndarray:
    """The times of the frames (see the module)."""
    start, end = float(key_times[0]), float(key_times[-1])
    last = max(0, math.ceil((end - start) * fps - GRID_TOLERANCE))
    if last >= MAX_FRAMES:
        raise doc.error(f"{clip.label} spans {start:g} .. {end:g} s: {last + 1} frames at {fps:g} "
                        f"fps, more than the {MAX_FRAMES} read")
    return start + np.arange(last + 1) / fps
