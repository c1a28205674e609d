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


READERS = ["sequence", "inria", "rosbag"]


@pytest.mark.parametrize("reader", READERS)
def test_io_readers_import_no_other_reader(reader):
    imported = _imports(PACKAGE / "io" / f"{reader}.py")
    others = {f"occlupose.io.{other}" for other in READERS if other != reader} | {"occlupose.io"}
    assert not imported & others, f"io/{reader}.py imports {sorted(imported & others)}; readers share io/recording.py only"


def test_open_recording_is_the_one_dispatch():
    users = [path.relative_to(PACKAGE).as_posix() for path in PACKAGE.rglob("*.py")
             if "is_rosbag(" in path.read_text(encoding="utf-8") and path.name not in ("rosbag.py", "__init__.py")]
    assert users == [], f"Expected the format chosen only in io/__init__.py (open_recording), also chosen in {users}"


@pytest.mark.parametrize("stage", ["grid", "labelling", "filters", "hypotheses", "occlusion", "body", "tracker"])
def test_stages_never_import_io(stage):
    imported = _imports(PACKAGE / f"{stage}.py")
    assert not {name for name in imported if name.startswith("occlupose.io")}, f"{stage}.py imports io: {sorted(imported)}"
