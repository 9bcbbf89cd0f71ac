"""The layers of DESIGN.md section 3: a module imports only from its own layer and those below.

transport < protocol < devices (titan_driver.devices, jr3) < arm < control < apps (titan_driver.apps,
console). titan_driver.errors, .units, .clock, .stop, .heap and .config sit below all of them. The simulator is a
separate program: it may use the driver's lower layers as a library, never its control or apps.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

LAYERS = {
    "titan_driver": 0,  # the package's own __init__ (a docstring and the version)
    "titan_driver.errors": 0,
    "titan_driver.units": 0,
    "titan_driver.clock": 0,
    "titan_driver.stop": 0,
    "titan_driver.heap": 0,
    "titan_driver.config": 0,
    "titan_driver.transport": 1,
    "titan_driver.protocol": 2,
    "titan_driver.wire": 2,  # the zenoh wire schema: keys, payloads, commands (driver, console, monitor)
    "titan_driver.devices": 3,
    "jr3": 3,
    "titan_driver.arm": 4,
    "titan_driver.control": 5,
    "titan_driver.apps": 6,
    "console": 6,
    "sim_device": 6,  # a program of its own; checked separately below
}


def layer_of(module: str) -> tuple[str, int] | None:
    best = None
    for prefix, level in LAYERS.items():
        if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, level)
    return best


def modules() -> list[tuple[str, Path]]:
    found = []
    for base, package_root in ((ROOT / "src", ROOT / "src"), (ROOT / "sim_device", ROOT)):
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(package_root).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            found.append((".".join(parts), path))
    return found


def imports_of(path: Path, module: str) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


@pytest.mark.parametrize(("module", "path"), modules(), ids=[m for m, _ in modules()])
def test_imports_go_only_downward(module: str, path: Path) -> None:
    own = layer_of(module)
    assert own is not None, f"{module} belongs to no layer"
    for imported in imports_of(path, module):
        other = layer_of(imported)
        if other is None:
            continue  # the standard library or a third-party package
        if own[0] == "sim_device":
            assert other[1] <= 4 or other[0] == "sim_device", f"the simulator {module} imports {imported}"
            continue
        if other[0] == "sim_device":
            assert own[1] == 6, f"{module} (layer {own[0]}) imports the simulator {imported}"
            continue
        assert other[1] <= own[1], f"{module} (layer {own[0]}) imports {imported} from the higher layer {other[0]}"


def test_the_console_speaks_the_wire_schema_not_the_drivers_apps() -> None:
    """The console and monitor import the wire schema (titan_driver.wire), never the driver's apps layer."""
    offenders = [
        f"{module} imports {imported}"
        for module, path in modules()
        if module.startswith("console")
        for imported in imports_of(path, module)
        if imported.startswith("titan_driver.apps")
    ]
    assert offenders == []
