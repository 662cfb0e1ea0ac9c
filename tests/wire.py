"""Tests' shorthand for a message built from a type name and plain fields, as the tables of cases hold them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from deepnncar.messages import SPECS, Msg


def make(name: str, fields: Mapping[str, Any], arrays: Mapping[str, np.ndarray] | None = None) -> Msg:
    """The message `name` with these fields, not validated (a Struct checks nothing when built: encode does)."""
    return SPECS[name].cls(**fields, **(arrays or {}))
