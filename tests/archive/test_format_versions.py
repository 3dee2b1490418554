"""The table of format versions (archive.format.LAYOUTS): each version's features, the version a
writer writes for the features it needs, the golden archives' layouts, and no module outside
archive/format.py learning a version's features from the keys of a header."""

import ast
from pathlib import Path

import pytest

from coddyac_batch.archive import read_archive
from coddyac_batch.archive.format import (
    BASE_VERSION,
    FEATURES,
    LAYOUTS,
    PREDICTORS,
    READABLE_VERSIONS,
    layout,
    layout_of,
    writer_version,
)

PACKAGE = Path(__file__).resolve().parents[2] / "coddyac_batch"
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"

#: What each version added (FORMAT.md's table of versions), written out again on purpose: the
#: table in format.py builds them up, and a slip there must show here.
_V7 = {"patches", "patch_rows", "recent_order", "partition", "weighted_predictor", "cells"}
EXPECTED_FEATURES = {
    1: set(),
    2: {"patches"},
    3: {"patches", "patch_rows"},
    4: {"patches", "patch_rows", "recent_order"},
    5: {"patches", "patch_rows", "recent_order", "partition"},
    6: {"patches", "patch_rows", "recent_order", "partition", "weighted_predictor"},
    7: _V7,
    8: _V7 | {"segments"},
    9: _V7 | {"polygons"},
    10: _V7 | {"segments", "polygons"},
    11: (_V7 - {"partition"}) | {"patch_meshes"},
    12: _V7 | {"traversal_order"},
    13: _V7 | {"segments", "traversal_order"},
    14: _V7 | {"polygons", "traversal_order"},
    15: _V7 | {"segments", "polygons", "traversal_order"},
}


def test_each_version_has_its_features():
    assert tuple(EXPECTED_FEATURES) == READABLE_VERSIONS
    for version, features in EXPECTED_FEATURES.items():
        assert layout(version).features == features, version
        assert all(layout(version).has(name) == (name in features) for name in FEATURES)
    assert len({layout.features for layout in LAYOUTS.values()}) == len(LAYOUTS)


def test_the_features_fit_the_fields_and_streams():
    for version in READABLE_VERSIONS:
        v = layout(version)
        assert ("patches" in v.header) == v.has("patches")
        assert ("cells" in v.header) == (v.has("cells") and not v.has("segments"))
        assert ("segments" in v.header) == v.has("segments")
        assert ("polygons" in v.header) == v.has("polygons") == ("polygons" in v.streams)
        assert ("vertex_order" in v.header) == v.has("traversal_order")
        assert ("patches" in v.streams) == (v.has("patches") and not v.has("patch_rows"))
        assert v.predictors == (PREDICTORS if version >= 6 else PREDICTORS[:2])


def test_an_unknown_feature_is_an_error_not_absent():
    with pytest.raises(KeyError, match="segment"):
        layout(8).has("segment")


@pytest.mark.parametrize("segments, polygons, any_order, version", [
    (False, False, False, 7), (True, False, False, 8), (False, True, False, 9), (True, True, False, 10),
    (False, False, True, 12), (True, False, True, 13), (False, True, True, 14), (True, True, True, 15)])
def test_writer_version_of_each_combination(segments, polygons, any_order, version):
    assert writer_version(segments, polygons, traversal_order=any_order) == version
    wanted = {name for name, on in (("segments", segments), ("polygons", polygons),
                                    ("traversal_order", any_order)) if on}
    assert layout(version).features == layout(BASE_VERSION).features | wanted


def test_standalone_patches_are_version_11_and_only_without_segments_or_polygons():
    assert writer_version(patch_meshes=True) == 11
    assert not layout(11).has("partition") and "connectivity" not in layout(11).streams
    assert layout(11).blob_streams == layout(3).blob_streams
    for segments, polygons in ((True, False), (False, True)):
        with pytest.raises(ValueError, match="no format version"):
            writer_version(segments, polygons, patch_meshes=True)


@pytest.mark.parametrize("version, segments, polygons", [(7, False, False), (8, True, False), (9, False, True),
                                                         (10, True, True), (11, False, False), (12, False, False),
                                                         (13, True, False), (14, False, True), (15, True, True)])
def test_the_golden_archives_have_their_versions_features(version, segments, polygons):
    archives = sorted((FIXTURES / f"v{version}").glob("*.zarr"))
    assert archives
    for path in archives:
        header = read_archive(path).header
        assert header["format_version"] == version
        assert layout_of(header).has("segments") == segments and layout_of(header).has("polygons") == polygons
        assert layout_of(header).has("cells")
        assert header.get("vertex_order") == ("traversal" if version >= 12 else None)


#: Header fields that some versions have and others lack: testing for one of them tells the
#: version's features, which is format.py's to say.
VARYING_KEYS = set(FEATURES) | {key for v in LAYOUTS.values() for key in v.header} - \
    {key for key in LAYOUTS[1].header if all(key in v.header for v in LAYOUTS.values())}


def _header_like(node) -> bool:
    """Whether an expression names a header, its fields or an archive's streams (not, say,
    ``contents.derived``, a cache keyed by the same words)."""
    if isinstance(node, ast.Name):
        return node.id in ("h", "header", "fields", "streams")
    if isinstance(node, ast.Attribute):
        return node.attr in ("header", "streams") or _header_like(node.value)
    if isinstance(node, ast.Subscript):
        return _header_like(node.value) or "LAYOUTS" in ast.unparse(node.value)
    return False


def header_key_tests(source: str) -> list[int]:
    """Lines of ``source`` that test whether a header (or its streams) holds a varying key:
    ``"segments" in header``, ``"polygons" not in contents.streams``, ``h.get("cells")``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare) and isinstance(node.left, ast.Constant) \
                and node.left.value in VARYING_KEYS:
            if any(isinstance(op, (ast.In, ast.NotIn)) and _header_like(right)
                   for op, right in zip(node.ops, node.comparators)):
                found.append(node.lineno)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" \
                and _header_like(node.func.value) and node.args and isinstance(node.args[0], ast.Constant) \
                and node.args[0].value in VARYING_KEYS:
            found.append(node.lineno)
    return found


def test_the_check_finds_header_key_tests_and_not_other_dicts():
    assert header_key_tests('if "segments" in header:\n    pass') == [1]
    assert header_key_tests('x = "polygons" not in contents.streams') == [1]
    assert header_key_tests('x = "cells" in LAYOUTS[v].header') == [1]
    assert header_key_tests('x = h.get("segments")') == [1]
    assert header_key_tests('x = "polygons" in contents.derived\ny = name in header\nz = header["segments"]') == []


def test_no_module_but_format_tests_header_keys_to_learn_features():
    found = [f"{path.relative_to(PACKAGE).as_posix()}:{line}" for path in sorted(PACKAGE.rglob("*.py"))
             if path.relative_to(PACKAGE).as_posix() != "archive/format.py"
             for line in header_key_tests(path.read_text(encoding="utf-8"))]
    assert not found, f"ask archive.format's layout (layout_of(header).has(...)) instead: {found}"
