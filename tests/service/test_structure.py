"""The service's shape, checked as CI checks its behaviour: ``mypy --strict`` passes on it and the public API,
its package has no import cycle and no module over 300 lines, and the latency tables' data model (tables,
catalog, families, fronts, the search) imports no measuring code."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVICE = ROOT / "easnet_search" / "service"
MAX_MODULE_LINES = 300


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``path`` imports, at any depth (lazy imports too; not ``TYPE_CHECKING``)."""
    found: set[str] = set()
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.Import):
                found.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = ".".join(package[: len(package) - child.level + 1] + [child.module or ""]).strip(".")
                base = child.module or "" if not child.level else base
                subs = [f"{base}.{a.name}" for a in child.names if f"{base}.{a.name}" in known]
                found.update(subs or [base])
            visit(child)

    visit(ast.parse(path.read_text()))
    return {m for m in found if m in known}


def test_the_service_package_has_no_import_cycle() -> None:
    paths = {_module_name(p): p for p in SERVICE.rglob("*.py")}
    graph = {name: _imports(path, set(paths)) - {name} for name, path in paths.items()}
    done: set[str] = set()

    def walk(name: str, stack: list[str]) -> None:
        if name in stack:
            raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(name) :], name]))
        if name in done:
            return
        for dep in sorted(graph[name]):
            walk(dep, [*stack, name])
        done.add(name)

    for name in sorted(graph):
        walk(name, [])


def test_no_service_module_is_over_300_lines() -> None:
    long = {p.name: n for p in SERVICE.rglob("*.py") if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, long


def test_the_table_data_model_imports_no_measuring_code() -> None:
    code = (
        "import sys\n"
        "import easnet_search.latency, easnet_search.latency.table, easnet_search.latency.catalog\n"
        "import easnet_search.latency.family, easnet_search.search.front_store, easnet_search.search.find\n"
        "measuring = ('backends', 'pieces', 'timing', 'profile', 'calibrate', 'level', 'onboard', 'profile_resize')\n"
        "print([m for m in sys.modules if m.rpartition('.')[2] in measuring and m.startswith('easnet_search.')])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.slow
def test_mypy_strict_passes_on_the_service_and_the_public_api() -> None:
    targets = ["easnet_search/service", "easnet_search/__init__.py"]  # the settings are pyproject.toml's [tool.mypy]
    out = subprocess.run([sys.executable, "-m", "mypy", *targets], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


def test_every_setting_is_in_the_readme_with_its_default() -> None:
    from easnet_search.service import Settings

    readme = (ROOT / "service" / "README.md").read_text()
    rows = dict(re.findall(r"^\| `(EASNET_[A-Z_]+)` \| ([^|]*) \|", readme, re.M))
    for name, field in Settings.model_fields.items():
        env = f"EASNET_{name.upper()}"
        assert env in rows, f"{env} is not in service/README.md's settings table"
        default = field.default
        if isinstance(default, bool):
            assert rows[env].strip() == str(default).lower(), (env, rows[env])
        elif isinstance(default, (int, float, str)):
            shown = f"{default:g}" if isinstance(default, float) else str(default)
            assert rows[env].strip() == shown, (env, rows[env])
