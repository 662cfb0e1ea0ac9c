"""Which packages the distribution holds. Everything else (metadata, dependencies, entry points) is in pyproject.toml.

- actors/ and hal/ install as deepnncar.actors and deepnncar.hal, so nothing named `actors` or `hal` lands in
  site-packages, and the folders still read as the design wants (docs/architecture.md).
- configs/, models/, qtables/ and data/ install as package data inside the package (deepnncar/configs, ...), where
  deepnncar/paths.py finds them in an installed wheel.
- Every sub-package under those folders is found by setuptools' namespace discovery, so a new one (or a folder of
  modules without __init__.py, such as deepnncar/lab/chaos_site) is never left out by a hand-written list.
"""

from __future__ import annotations

from setuptools import find_namespace_packages, setup

CODE = {"deepnncar": "deepnncar", "deepnncar.actors": "actors", "deepnncar.hal": "hal"}
DATA = {
    "deepnncar.configs": "configs",
    "deepnncar.models": "models",
    "deepnncar.qtables": "qtables",
    "deepnncar.data": "data",
}


def discover(roots: dict[str, str]) -> list[str]:
    packages = []
    for name, folder in roots.items():
        packages.append(name)
        found = find_namespace_packages(folder, exclude=["__pycache__", "*.__pycache__"])
        packages += [f"{name}.{sub}" for sub in found if all(part.isidentifier() for part in sub.split("."))]
    return packages


setup(
    package_dir={**CODE, **DATA},
    packages=discover(CODE) + discover(DATA),
    package_data={
        "deepnncar": ["py.typed"],
        "deepnncar.web.static": ["*.html", "*.js", "*.css"],  # the dashboard's page (docs/web.md)
        "deepnncar.configs": ["*.yaml"],
        "deepnncar.configs.tracks": ["*.yaml"],
        "deepnncar.models": ["*"],
        "deepnncar.qtables": ["*"],
        "deepnncar.data": ["real-car/*"],  # the real car's measurements the simulator is matched to
    },
    # the car's own calibration (`deepnncar calibrate`) belongs to that car, not to the package
    exclude_package_data={"deepnncar.configs": ["car.yaml"]},
)
