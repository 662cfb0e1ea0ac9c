"""Where the project's shipped files live (configs, tracks, models, Q-tables), and where the car's calibration goes.

Two layouts: a checkout (editable install, `pip install -e .`) keeps configs/, models/ and qtables/ beside the
package; a wheel ships them inside it, as deepnncar/configs, deepnncar/models and deepnncar/qtables (pyproject.toml).
"""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
CAR_CONFIG = "car.yaml"


def _installed() -> bool:
    return (_PACKAGE / "configs").is_dir()


def project_root() -> Path:
    """The folder holding configs/, models/ and qtables/.

    DEEPNNCAR_HOME overrides it; otherwise the package itself when installed from a wheel, else the checkout this
    package was installed from (editable).
    """
    override = os.environ.get("DEEPNNCAR_HOME")
    if override:
        return Path(override)
    return _PACKAGE if _installed() else _PACKAGE.parent


def configs_dir() -> Path:
    return project_root() / "configs"


def tracks_dir() -> Path:
    return configs_dir() / "tracks"


def models_dir() -> Path:
    return project_root() / "models"


def car_config_path() -> Path:
    """The car's calibrated config, which `deepnncar calibrate` writes and `deepnncar up --hal car` loads.

    configs/car.yaml of DEEPNNCAR_HOME or of the checkout; an installed wheel keeps it out of site-packages, in
    $XDG_CONFIG_HOME/deepnncar/car.yaml (~/.config/deepnncar/car.yaml), where reinstalling does not remove it.
    """
    if os.environ.get("DEEPNNCAR_HOME") or not _installed():
        return configs_dir() / CAR_CONFIG
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "deepnncar" / CAR_CONFIG


def resolve_shipped(name: str | Path) -> Path:
    """A relative path is taken from the working directory when it exists there, else as a shipped file under the
    project root (models/lec.onnx); absolute paths stay."""
    path = Path(name).expanduser()
    if path.is_absolute() or path.exists():
        return path.resolve()
    return project_root() / path


def cache_dir() -> Path:
    """Where built artefacts are kept (tarp textures, track tables): $DEEPNNCAR_CACHE, else $XDG_CACHE_HOME/deepnncar,
    else ~/.cache/deepnncar."""
    if os.environ.get("DEEPNNCAR_CACHE"):
        return Path(os.environ["DEEPNNCAR_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "deepnncar"
