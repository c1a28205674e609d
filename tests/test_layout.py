"""The package's layering, read from the source: the io readers import none of each other (one
dispatch, :func:`occlupose.io.open_recording`), and the stages of the paper never import io."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import occlupose

PACKAGE = Path(occlupose.__file__).parent


def _imports(path: Path) -> set[str]:
    """Modules ``path`` imports, resolved to dotted names inside ``occlupose`` (relative imports included),
    whether at the top or inside a function."""
    module = ".".join(("occlupose",) + path.relative_to(PACKAGE).with_suffix("").parts)
    package = module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                name = f"{base}.{node.module}" if node.module else base
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{alias.name}" for alias in node.names)
    return found


READERS = ["sequence", "inria", "rosbag", "mkv"]


@pytest.mark.parametrize("reader", READERS)
def test_io_readers_import_no_other_reader(reader):
    imported = _imports(PACKAGE / "io" / f"{reader}.py")
    others = {f"occlupose.io.{other}" for other in READERS if other != reader} | {"occlupose.io"}
    assert not imported & others, f"io/{reader}.py imports {sorted(imported & others)}; readers share io/recording.py only"


def test_open_recording_is_the_one_dispatch():
    users = [path.relative_to(PACKAGE).as_posix() for path in PACKAGE.rglob("*.py")
             if "is_rosbag(" in path.read_text(encoding="utf-8") and path.name not in ("rosbag.py", "__init__.py")]
    assert users == [], f"Expected the format chosen only in io/__init__.py (open_recording), also chosen in {users}"


@pytest.mark.parametrize("stage", ["grid", "labelling", "filters", "raycast", "hypotheses", "scoring", "occlusion", "body", "person", "tracker"])
def test_stages_never_import_io(stage):
    imported = _imports(PACKAGE / f"{stage}.py")
    assert not {name for name in imported if name.startswith("occlupose.io")}, f"{stage}.py imports io: {sorted(imported)}"


def test_the_readme_is_for_users():
    """Issue 22: at most 200 lines, no commit hashes or temporary paths, its picture and every file it
    links to present."""
    import re

    root = PACKAGE.parent.parent
    readme = (root / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 200
    assert not re.search(r"\b[0-9a-f]{7,40}\b", readme), re.findall(r"\b[0-9a-f]{7,40}\b", readme)
    assert "/tmp" not in readme
    links = re.findall(r"\]\(([^)#]+)\)", readme)
    assert "docs/images/demo_frame.png" in links
    missing = [link for link in links if not (root / link).exists()]
    assert not missing, f"the README links to files that are not there: {missing}"


def _module_name(path: Path) -> str:
    parts = ("occlupose",) + path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(path: Path, modules: set) -> set:
    """The package's modules that ``path`` imports at its top level (where a cycle breaks an import)."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(node.level - 1):
                base = base.rsplit(".", 1)[0]
            name = (f"{base}.{node.module}" if node.module else base) if node.level else (node.module or "")
            found.update(n for n in (name, *(f"{name}.{a.name}" for a in node.names)) if n in modules)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name in modules)
    return found - {module}


def test_no_module_over_450_lines_and_no_import_cycle():
    """Issue 22: modules of a readable size; the package's top-level imports form no cycle."""
    paths = sorted(PACKAGE.rglob("*.py"))
    long = {path.relative_to(PACKAGE).as_posix(): n for path in paths
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > 450}
    assert not long, f"modules over 450 lines: {long}"
    modules = {_module_name(path) for path in paths}
    graph = {_module_name(path): _top_level_imports(path, modules) for path in paths}
    state: dict[str, int] = {}

    def visit(node, trail):
        state[node] = 1
        for nxt in sorted(graph.get(nxt_ := node, ())):
            if state.get(nxt) == 1:
                raise AssertionError(f"import cycle: {' -> '.join(trail + [nxt])}")
            if nxt not in state:
                visit(nxt, trail + [nxt])
        state[nxt_] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
