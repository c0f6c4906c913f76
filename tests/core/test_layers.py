# SPDX-License-Identifier: GPL-2.0-or-later
"""The core's layers, read from its imports (every import, those inside functions too).

Each part of the core (a sub-package, or a module at the top) may import only the parts listed
for it here, and nothing private (a leading underscore) from another part."""
import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[2] / "core"

RECORDS = {"errors", "hierarchy", "options"}
# part -> the parts it may import besides itself
ALLOWED = {
    "errors": set(),
    "hierarchy": {"errors"},
    "options": {"errors"},
    "engine": RECORDS,  # numpy only: no GDAL, no files, no processes
    "parallel": {"errors"},
    "safe_output": {"errors"},
    "dem": RECORDS | {"engine"},
    "geopackage": RECORDS | {"dem", "safe_output", "parallel"},
    "tiling": RECORDS | {"engine", "dem"},
    "tools": RECORDS | {"engine", "dem", "geopackage", "safe_output", "parallel"},  # parallel: the terrain tiles
    "pipeline": RECORDS | {"engine", "dem", "geopackage", "parallel", "safe_output", "tiling"},
    "__main__": RECORDS | {"pipeline", "tools"},
    "__init__": RECORDS | {"engine", "dem", "geopackage", "pipeline", "safe_output"},
}


def part_of(module):
    """'core.engine.mesh' -> 'engine'; 'core.dem' -> 'dem'; 'core' -> '__init__'."""
    names = module.split(".")
    return names[1] if len(names) > 1 else "__init__"


def imports(path):
    """(line, module imported, names taken from it) for every import in the file at `path`."""
    module = ".".join(path.relative_to(CORE.parent).with_suffix("").parts)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    if path.name == "__init__.py":
        module = package
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            names = [alias.name for alias in node.names]
            if not node.module and node.level:  # from . import a, b: each one a module
                for name in names:
                    yield node.lineno, f"{target}.{name}", []
            else:
                yield node.lineno, target, names


def core_files():
    return sorted(p for p in CORE.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_part_of_the_core_is_listed():
    parts = {part_of(".".join(p.relative_to(CORE.parent).with_suffix("").parts)) for p in core_files()}
    assert parts == set(ALLOWED)


@pytest.mark.parametrize("path", core_files(), ids=lambda p: str(p.relative_to(CORE)))
def test_imports_run_one_way(path):
    me = part_of(".".join(path.relative_to(CORE.parent).with_suffix("").parts))
    wrong = []
    for line, target, names in imports(path):
        if target != "core" and not target.startswith("core."):
            continue
        theirs = part_of(target)
        if theirs != me and theirs not in ALLOWED[me]:
            wrong.append(f"line {line}: {me} imports {target}")
        if theirs != me:
            wrong.extend(f"line {line}: {me} imports the private {name} of {target}"
                         for name in names if name.startswith("_"))
    assert not wrong, "\n".join(wrong)


def test_the_checker_sees_a_wrong_import(tmp_path):
    """A test that cannot fail is no test: an engine module importing the GeoPackage is caught."""
    engine = CORE / "engine"
    fake = engine / "_layer_probe.py"
    fake.write_text("def f():\n    from ..geopackage.writer import _Writer\n", encoding="utf-8")
    try:
        with pytest.raises(AssertionError, match="engine imports core.geopackage.writer"):
            test_imports_run_one_way(fake)
        with pytest.raises(AssertionError, match="private _Writer"):
            test_imports_run_one_way(fake)
    finally:
        fake.unlink()


@pytest.mark.parametrize("path", sorted((CORE / "engine").glob("*.py")), ids=lambda p: p.name)
def test_the_engine_is_numpy_only(path):
    """No GDAL, no SQLite, no processes: the engine is given arrays and callables."""
    outside = {target.split(".")[0] for _, target, _ in imports(path)}
    assert not outside & {"osgeo", "sqlite3", "multiprocessing", "concurrent", "subprocess", "pyproj",
                          "fiona", "dask", "distributed", "qgis"}, outside
