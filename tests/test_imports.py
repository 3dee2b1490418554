"""The import graph of coddyac_batch: the library never imports its jobs, and has no cycle.

The modules are parsed with ``ast``, never imported: cheap, and a cycle cannot hide behind the
order in which modules happen to be imported. Every import statement counts, also one inside a
function, since a deferred import is how a cycle is usually smuggled back in.
(tests/io/test_io_imports.py checks the layers of coddyac_batch.io with the same functions.)
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def module_files(directory: Path, package: str) -> dict[str, tuple[Path, bool]]:
    """Dotted name -> (file, is a package ``__init__``) of every ``.py`` under ``directory``."""
    modules = {}
    for path in sorted(directory.rglob("*.py")):
        parts = [package, *path.relative_to(directory).with_suffix("").parts]
        is_package = parts[-1] == "__init__"
        if is_package:
            parts.pop()
        modules[".".join(parts)] = (path, is_package)
    return modules


def imported_modules(path: Path, module: str, is_package: bool, known) -> set[str]:
    """The modules of ``known`` that ``module`` (the file ``path``) imports anywhere.

    ``from X import name`` is a dependency on the submodule ``X.name`` when there is one, else
    on ``X`` (for a package, its ``__init__``); relative imports are resolved against the
    module's package.
    """
    package = module if is_package else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                target = f"{base}.{target}" if target else base
            for alias in node.names:
                submodule = f"{target}.{alias.name}"
                found.add(submodule if submodule in known else target)
    return {name for name in found if name in known and name != module}


def import_graph(directory: Path, package: str) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports."""
    modules = module_files(directory, package)
    return {
        name: imported_modules(path, name, is_package, modules)
        for name, (path, is_package) in modules.items()
    }


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as ``[a, b, ..., a]``, or None when it is acyclic."""
    state: dict[str, str] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        stack.append(node)
        for successor in sorted(graph.get(node, ())):
            if state.get(successor) == "open":
                return stack[stack.index(successor):] + [successor]
            if successor not in state:
                cycle = visit(successor)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None




def _imports_anywhere(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names.add(node.module)
    return names


def test_the_library_never_imports_its_jobs():
    offenders = {}
    for path in sorted((ROOT / "coddyac_batch").rglob("*.py")):
        jobs = sorted(n for n in _imports_anywhere(path) if n.split(".")[0] == "pipelines")
        if jobs:
            offenders[str(path.relative_to(ROOT))] = jobs
    assert not offenders


def test_the_library_has_no_import_cycle():
    cycle = find_cycle(import_graph(ROOT / "coddyac_batch", "coddyac_batch"))
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


#: The library's parts, lowest first (docs/ARCHITECTURE.md, "The package map"): each imports only
#: parts of earlier rows; parts of one row import none of each other.
LAYERS = (
    ("errors",),
    ("common",),
    ("storage", "entropy"),
    ("predict", "metrics", "connectivity", "pca", "io"),
    ("archive",),
    ("patches",),
    ("codec",),
    ("api", "evaluate", "testing"),
    ("view",),
    ("__init__",),
)


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_each_part_of_the_library_imports_only_lower_rows():
    rank = {part: row for row, parts in enumerate(LAYERS) for part in parts}
    graph = import_graph(ROOT / "coddyac_batch", "coddyac_batch")
    unknown = sorted({_part(m) for m in graph} - set(rank))
    assert not unknown, f"give {unknown} a row in LAYERS"
    upward = sorted(
        f"{module} imports {dep}"
        for module, deps in graph.items() for dep in deps
        if _part(dep) != _part(module) and rank[_part(dep)] >= rank[_part(module)]
    )
    assert not upward, "imports that do not go down a row: " + "; ".join(upward)


def test_graph_resolution(tmp_path):
    # The rules of imported_modules on a made-up package: `from . import b` is b (a submodule),
    # `from . import VALUE` is the package, deferred and absolute imports count, outsiders do not.
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "VALUE = 1\nfrom . import a\n",
        "a.py": "from . import b, VALUE\nimport os\n",
        "b.py": "def f():\n    from pkg.sub import c\n",
        "sub/__init__.py": "",
        "sub/c.py": "from .. import b\nfrom ..a import x\nimport numpy\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    graph = import_graph(pkg, "pkg")
    assert graph == {
        "pkg": {"pkg.a"},
        "pkg.a": {"pkg.b", "pkg"},
        "pkg.b": {"pkg.sub.c"},
        "pkg.sub": set(),
        "pkg.sub.c": {"pkg.b", "pkg.a"},
    }
    assert find_cycle(graph) == ["pkg", "pkg.a", "pkg"]
    assert find_cycle({"x": {"y"}, "y": set()}) is None


def test_the_command_line_starts_without_the_heavy_libraries():
    # `coddyac --help` and a mistyped option answer at once: the commands import what they run.
    import subprocess
    import sys
    heavy = ("zarr", "numba", "dask", "trimesh", "fsspec")
    code = f"import sys, pipelines.cli; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_every_folder_of_the_library_is_a_package_that_a_wheel_carries():
    # setuptools' find_packages (pyproject.toml) skips a folder without __init__.py: an editable
    # install would still import it, a wheel would not hold it.
    for directory in (ROOT / "coddyac_batch", ROOT / "pipelines"):
        missing = sorted(str(d.relative_to(ROOT)) for d in directory.rglob("*")
                         if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))
                         and not (d / "__init__.py").exists())
        assert not missing, f"folders without __init__.py: {missing}"
