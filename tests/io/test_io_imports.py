"""The import graph of coddyac_batch.io: acyclic, and the formats import only the base modules.

A format may be a subpackage (``gltf``, ``usd``, ``store``): its parts (``gltf.document``, ...)
import each other and the base modules, never another format, and nothing outside the format
imports them (the dispatch module imports the format's package).

The modules are parsed with ``ast``, never imported: cheap, and a cycle cannot hide behind the
order in which modules happen to be imported. Every import statement counts, also one inside a
function, since a deferred import is how a cycle is usually smuggled back in.
"""

from __future__ import annotations

from pathlib import Path

from tests.test_imports import find_cycle, import_graph

PACKAGE = "coddyac_batch.io"
IO_DIR = Path(__file__).resolve().parents[2] / "coddyac_batch" / "io"

#: The layers of coddyac_batch.io, by module name (``__init__`` is the package itself; a format's
#: parts are named ``FORMAT.PART`` and are in the format's layer). A module may import modules of
#: its own layer or of a layer before it, except that a format imports no other format.
BASE = {"animation", "source", "sink", "mesh", "_obj_kernels", "frame_major", "triangulate", "faces_file"}
FORMATS = {"npz", "frames", "pc2", "mdd", "store", "gltf", "usd"}
#: Sources over other sources, which may use any format (``reordered`` spools into a PC2 file).
OVER_SOURCES = {"reordered"}
DISPATCH = {"dispatch"}
#: What other code imports: the package (nothing inside it may import it).
TOP = {"__init__"}


def _short(name: str) -> str:
    return "__init__" if name == PACKAGE else name.removeprefix(PACKAGE + ".")


def _layer_name(module: str) -> str:
    """The format (or other top-level module) a module belongs to: ``gltf`` for ``gltf.writer``."""
    return module.partition(".")[0]


def _io_graph() -> dict[str, set[str]]:
    return {
        _short(name): {_short(d) for d in deps}
        for name, deps in import_graph(IO_DIR, PACKAGE).items()
    }


def test_every_module_has_a_layer():
    unknown = {m for m in _io_graph() if _layer_name(m) not in BASE | FORMATS | OVER_SOURCES | DISPATCH | TOP}
    assert not unknown, f"give {sorted(unknown)} a layer in {Path(__file__).name}"


def test_import_graph_is_acyclic():
    cycle = find_cycle(_io_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_formats_import_only_base_modules():
    graph = _io_graph()
    formats = [m for m in graph if _layer_name(m) in FORMATS]
    assert set(FORMATS) <= set(formats), f"formats missing: {sorted(set(FORMATS) - set(formats))}"
    for module in sorted(formats):
        others = {d for d in graph[module] if d not in BASE and _layer_name(d) != _layer_name(module)}
        assert not others, (
            f"{module} imports {sorted(others)}: a format imports only {sorted(BASE)} and its "
            "own parts, never another format or the dispatch module"
        )


def test_only_a_format_imports_its_parts():
    graph = _io_graph()
    for module, deps in sorted(graph.items()):
        foreign = {d for d in deps if "." in d and _layer_name(d) != _layer_name(module)}
        assert not foreign, f"{module} imports {sorted(foreign)}, parts of another format"


def test_base_modules_import_no_format():
    graph = _io_graph()
    for module in sorted(BASE):
        assert graph[module] <= BASE, f"base module {module} imports {sorted(graph[module] - BASE)}"


def test_only_the_top_imports_the_dispatch_and_nothing_imports_the_top():
    graph = _io_graph()
    for module, deps in sorted(graph.items()):
        assert not deps & TOP, f"{module} imports {sorted(deps & TOP)}"
        if module not in TOP:
            assert not deps & DISPATCH, f"{module} imports the dispatch module"
