"""Tools that make inputs for the benchmarks (not part of the codec).

:mod:`.loop_subdivide` builds large animated test meshes the way the CoDDyaC paper describes its
dense scenario: a low-poly animation smoothed into a dense mesh by Loop subdivision, applied as
one sparse linear operator to every frame and written chunk by chunk to a zarr v3 trajectory
store (``python -m tools.loop_subdivide --help``).
"""

from __future__ import annotations

__all__ = ["loop_operator", "ping_pong_indices", "subdivide", "write_subdivided_store"]


def __getattr__(name: str):
    # Lazy, so that ``python -m tools.loop_subdivide`` does not import the module
    # twice (runpy warns when the package has already imported it).
    if name in __all__:
        from tools import loop_subdivide

        return getattr(loop_subdivide, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
