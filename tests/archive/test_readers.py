"""One table of readers: every readable version has its layout and its reader, and no module
outside the readers asks which version it reads."""

import ast
from pathlib import Path

from coddyac_batch.archive.format import (
    BASE_VERSION,
    LAYOUTS,
    PATCH_MESHES_VERSION,
    POLYGONS_VERSION,
    READABLE_VERSIONS,
    SEGMENTED_POLYGONS_VERSION,
    SEGMENTED_VERSION,
    writer_version,
)
from coddyac_batch.codec.readers import READERS, SEGMENTED_VERSIONS

PACKAGE = Path(__file__).resolve().parents[2] / "coddyac_batch"
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"

#: Where a version may be compared: the readers themselves, the header check of the archive
#: layer, the stream features that appear from some version on, and io/ (the versions of the
#: input formats, PC2 and trajectory stores, not of the archive).
ALLOWED = ("codec/readers/", "archive/header.py", "connectivity/codec.py", "connectivity/vertex_order.py", "io/")


def test_every_readable_version_has_a_layout_a_reader_and_golden_fixtures():
    # Versions 8 and 10 are read segment by segment, each a version-7 archive (readers.segment_views).
    assert tuple(LAYOUTS) == READABLE_VERSIONS == tuple(sorted({*READERS, *SEGMENTED_VERSIONS}))
    assert not set(READERS) & set(SEGMENTED_VERSIONS)
    renumbered = {writer_version(s, p, traversal_order=True) for s in (False, True) for p in (False, True)}
    renumbered_segments = sorted(v for v in renumbered if LAYOUTS[v].has("segments"))
    assert (SEGMENTED_VERSION, SEGMENTED_POLYGONS_VERSION, *renumbered_segments) == SEGMENTED_VERSIONS
    # What writers write: the newest of each kind (triangles or polygons, segments or not, the
    # mesh coded whole or in standalone patches, the input's numbering or --any-order's).
    whole_mesh = [v for v in READERS if v not in (POLYGONS_VERSION, PATCH_MESHES_VERSION, *renumbered)]
    assert max(whole_mesh) == BASE_VERSION and max(v for v in READERS if v not in renumbered) == PATCH_MESHES_VERSION
    assert max(v for v in SEGMENTED_VERSIONS if v not in renumbered) == SEGMENTED_POLYGONS_VERSION
    assert {int(p.name[1:]) for p in FIXTURES.glob("v*") if p.is_dir()} == set(READABLE_VERSIONS)


def _names_a_version(node) -> bool:
    if isinstance(node, ast.Subscript):
        return isinstance(node.slice, ast.Constant) and node.slice.value == "format_version"
    return isinstance(node, ast.Name) and node.id in ("version", "format_version")


def test_no_module_outside_the_readers_compares_format_versions():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(PACKAGE).as_posix()
        if relative.startswith(ALLOWED):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Compare) and any(map(_names_a_version, [node.left, *node.comparators])):
                found.append(f"{relative}:{node.lineno}")
    assert not found, f"version branches outside coddyac_batch/codec/readers: {found}"
