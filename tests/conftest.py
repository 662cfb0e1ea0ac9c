"""Test-wide settings."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(autouse=True, scope="session")
def private_texture_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Built tarp textures go to a session folder (shared by the tests and the processes they start), not ~/.cache."""
    path = tmp_path_factory.mktemp("cache")
    previous = os.environ.get("DEEPNNCAR_CACHE")
    os.environ["DEEPNNCAR_CACHE"] = str(path)
    yield path
    if previous is None:
        os.environ.pop("DEEPNNCAR_CACHE", None)
    else:
        os.environ["DEEPNNCAR_CACHE"] = previous


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A short private folder for runs of the stack: its runtime directory goes under it, and ipc socket paths
    are limited to ~100 bytes, which pytest's own tmp_path can exceed."""
    path = Path(tempfile.mkdtemp(prefix="dnc-"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def tmp_path(short_tmp: Path) -> Path:
    """Every test's folder is short: many start the stack under it, and pytest's own tmp_path grows with the test's
    name and the session's number past what an ipc socket path may hold."""
    return short_tmp
