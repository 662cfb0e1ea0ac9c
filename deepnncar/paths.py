"""Where the project's shipped files live (configs, tracks, models, Q-tables)."""

from __future__ import annotations

import os
from pathlib import Path


def project_root() -> Path:
    """The folder holding configs/, models/ and qtables/.

    DEEPNNCAR_HOME overrides it; otherwise it is the checkout this package was installed from (editable).
    """
    override = os.environ.get("DEEPNNCAR_HOME")
    if override:
        return Path(override)
    return Path(__file__).resolve().parent.parent


def configs_dir() -> Path:
    return project_root() / "configs"


def tracks_dir() -> Path:
    return configs_dir() / "tracks"


def models_dir() -> Path:
    return project_root() / "models"


def qtables_dir() -> Path:
    return project_root() / "qtables"


def resolve_shipped(name: str | Path) -> Path:
    """A relative path is taken from the working directory when it exists there, else as a shipped file under the
    project root (models/lec.onnx); absolute paths stay."""
    path = Path(name).expanduser()
    if path.is_absolute() or path.exists():
        return path.resolve()
    return project_root() / path
