"""Imports only run down the layers (docs/architecture.md, "Layers and the import rule").

apps -> actors -> runtime -> hal -> messaging -> brain: a module may import its own layer and the layers below it,
never one above; only the apps (lab, commands, report, cli, the desk client's program) import the lab. The HAL's
contract (its Protocols and its config section) is a port: every layer may import it, and it imports nothing of ours.

Every import counts: at the top, inside a function (the lazy ones that keep actors small) and under TYPE_CHECKING.
The check reads the source with `ast` rather than running import-linter: import-linter's graph (grimp) is built by
walking the top-level package's folder, and deepnncar.actors and deepnncar.hal live in actors/ and hal/ (setup.py's
package_dir), so it would not see them.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Top to bottom. A module's layer is the one of its longest matching prefix.
LAYERS: dict[str, tuple[str, ...]] = {
    "apps": (
        "deepnncar.lab",
        "deepnncar.commands",
        "deepnncar.report",
        "deepnncar.cli",
        "deepnncar.client.app",  # the desk client's program; its key and pad mapping (client.controls) is brain
    ),
    "actors": ("deepnncar.actors",),
    "runtime": (
        "deepnncar.runtime",
        # the resource manager's parts that speak on the bus, beside the pure forecaster and policy they serve
        "deepnncar.resources.fog_link",
        "deepnncar.resources.fog_server",
        "deepnncar.resources.rl_router",
        "deepnncar.resources.rl_service",
        "deepnncar.web.server",  # the dashboard's HTTP/WebSocket server; the dashboard's state is brain
    ),
    "hal": ("deepnncar.hal",),
    "messaging": ("deepnncar.messaging",),
    "brain": ("deepnncar",),
}
ORDER = list(LAYERS)
PORTS = ("deepnncar.hal.interfaces", "deepnncar.hal.car.params")
LAB = "deepnncar.lab"


def package_roots(root: Path) -> dict[str, Path]:
    """setup.py's CODE mapping (installed package -> folder), read from its source so the two never disagree."""
    tree = ast.parse((root / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "CODE" for t in node.targets):
            return {name: root / folder for name, folder in ast.literal_eval(node.value).items()}
    raise AssertionError("setup.py has no CODE mapping")


def modules(roots: dict[str, Path]) -> dict[str, Path]:
    """Every module of the installed packages, by dotted name."""
    found: dict[str, Path] = {}
    for name, folder in roots.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([name, *parts])] = path
    return found


def imports(module: str, path: Path) -> Iterator[tuple[int, str]]:
    """(line, imported name) for every import of the project's modules, relative ones resolved."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package[: len(package) - node.level + 1], *([base] if base else [])])
            for alias in node.names:
                yield node.lineno, f"{base}.{alias.name}"  # a module or a name in one: the prefix decides


def layer(module: str) -> str | None:
    best = max(
        (
            (len(p), name)
            for name, prefixes in LAYERS.items()
            for p in prefixes
            if module == p or module.startswith(p + ".")
        ),
        default=None,
    )
    return None if best is None else best[1]


def is_port(module: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in PORTS)


def violations(roots: dict[str, Path]) -> list[str]:
    found = modules(roots)
    out = []
    for module, path in found.items():
        src = layer(module)
        assert src is not None, module
        top = max((r for r in roots if module == r or module.startswith(r + ".")), key=len)
        for line, name in imports(module, path):
            dst = layer(name)
            if dst is None:
                continue  # not ours
            where = f"{path.relative_to(roots[top].parent)}:{line} {module} imports {name}"
            if is_port(module):
                out.append(f"{where}: the HAL's contract imports nothing of the project")
            elif name.startswith(LAB) and src != "apps":
                out.append(f"{where}: only the apps import the lab")
            elif not is_port(name) and ORDER.index(dst) < ORDER.index(src):
                out.append(f"{where}: {src} imports {dst}, a layer above it")
    return out


def test_imports_only_run_down() -> None:
    roots = package_roots(ROOT)
    found = modules(roots)
    # the walk sees the packages setup.py maps from other folders, so the check is not vacuous for them
    assert {"deepnncar.actors.gpio", "deepnncar.hal.factory", "deepnncar.runtime.supervisor"} <= set(found)
    assert violations(roots) == []


def _plant(root: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return {"deepnncar": root / "deepnncar", "deepnncar.actors": root / "actors", "deepnncar.hal": root / "hal"}


def test_a_planted_violation_is_caught(tmp_path: Path) -> None:
    roots = _plant(
        tmp_path,
        {
            "deepnncar/__init__.py": "",
            "deepnncar/config.py": "",
            "deepnncar/sim/__init__.py": "",
            "deepnncar/sim/world.py": (
                "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from deepnncar.lab.lockstep import R\n"
            ),
            "deepnncar/messaging/bus.py": "def f():\n    from deepnncar.runtime import supervisor\n",
            "deepnncar/runtime/supervisor.py": "from deepnncar.actors.base import x\nfrom ..hal import interfaces\n",
            "deepnncar/lab/lockstep.py": "from deepnncar.actors import gpio\n",
            "actors/__init__.py": "",
            "actors/base.py": "from ..runtime import supervisor\nfrom .gpio import y\n",
            "actors/gpio.py": "from deepnncar.hal.factory import open_pwm\n",
            "hal/interfaces.py": "from deepnncar.config import Config\n",
            "hal/factory.py": "from deepnncar.messaging.bus import Bus\nfrom deepnncar import config\n",
        },
    )
    found = violations(roots)
    assert sorted(line.split(": ", 1)[0].split(" ", 1)[0] for line in found) == [
        "deepnncar/messaging/bus.py:2",  # lazy, inside a function
        "deepnncar/runtime/supervisor.py:1",  # runtime -> actors
        "deepnncar/sim/world.py:3",  # under TYPE_CHECKING, and the lab
        "hal/interfaces.py:1",  # a port importing the project
    ], found
    assert "only the apps import the lab" in next(v for v in found if "world.py" in v)
