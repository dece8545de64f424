"""The import rule of docs/architecture.md, checked on the source: data flows one way and the
fixtures stay out of the product.

- Only ``assys.app`` (and the tests) import ``assys.sim``; nothing imports ``assys.app`` except
  the command line (``assys.cli``, which lists the subcommand modules) and ``app`` itself.
- No module of the device and pipeline packages (``robot``, ``cameras``, ``perception``,
  ``avoidance``, ``supervisor``) imports ``sim`` or ``app``; ``supervisor`` is the top of the
  product, so nothing below it (those packages and the top-level modules) imports it either.

Imports are read with ``ast`` (module-level and function-level ones alike, relative ones
resolved), so a lazy import inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "assys"

BELOW_SUPERVISOR = (
    "robot",
    "cameras",
    "perception",
    "avoidance",
    "geometry",
    "corners",
    "matching",
    "transforms",
    "box",
    "config_tables",
    "calibration",
)
PRODUCT = BELOW_SUPERVISOR + ("supervisor", "web")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set:
    """Every ``assys...`` module name ``path`` imports (relative imports resolved)."""
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.split(".")[0] == "assys")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "assys":
                continue
            found.add(target)
            found.update(f"{target}.{alias.name}" for alias in node.names)  # from . import sim
    return found


def _area(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _sources():
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 40, f"only {len(files)} sources under {PACKAGE}"
    return files


def _violations(rule):
    bad = []
    for path in _sources():
        module = _module_name(path)
        for target in imports_of(path):
            if rule(module, target):
                bad.append(f"{module} imports {target}")
    return sorted(set(bad))


def test_the_import_reader_sees_relative_lazy_and_package_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "assys" / "robot"
    pkg.mkdir(parents=True)
    source = pkg / "x.py"
    source.write_text(
        "import numpy\nfrom .link import A\nfrom .. import sim\ndef f():\n    from ..app.run import build_supervisor\n"
    )
    monkeypatch.setattr(__import__(__name__), "PACKAGE", tmp_path / "assys")
    assert imports_of(source) == {
        "assys.robot.link",
        "assys.robot.link.A",
        "assys",
        "assys.sim",
        "assys.app.run",
        "assys.app.run.build_supervisor",
    }


def test_only_app_imports_the_simulator():
    def rule(module, target):
        return _area(target) == "sim" and _area(module) not in ("sim", "app")

    assert _violations(rule) == []


def test_nothing_but_the_command_line_imports_app():
    def rule(module, target):
        return _area(target) == "app" and _area(module) != "app" and module != "assys.cli"

    assert _violations(rule) == []


@pytest.mark.parametrize("upper", ["supervisor", "web"])
def test_nothing_below_the_supervisor_imports_it_or_the_dashboard(upper):
    def rule(module, target):
        return _area(target) == upper and _area(module) in BELOW_SUPERVISOR

    assert _violations(rule) == []


def test_product_packages_never_import_fixtures_or_wiring():
    def rule(module, target):
        return _area(module) in PRODUCT and _area(target) in ("sim", "app")

    assert _violations(rule) == []
