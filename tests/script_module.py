"""The project's scripts/ as importable modules, for tests of their functions (scripts are not a package)."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

from deepnncar.paths import project_root


def load_script(name: str) -> ModuleType:
    """scripts/NAME.py, imported as module NAME and registered in sys.modules (a script's dataclasses look their
    module up there)."""
    path = project_root() / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
