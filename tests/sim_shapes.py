"""Track shapes the simulator tests build from values."""

from __future__ import annotations

import math


def stadium(straight: float = 4.0, r: float = 1.0, n: int = 40) -> list[tuple[float, float]]:
    """A long stadium (CCW), starting at the beginning of the bottom straight, on a big tarp."""
    pts = []
    per = 2 * straight + 2 * math.pi * r
    for k in range(n):
        d = per * k / n
        if d < straight:
            pts.append((1.5 + d, 1.5))
        elif d < straight + math.pi * r:
            a = (d - straight) / r
            pts.append((1.5 + straight + r * math.sin(a), 1.5 + r - r * math.cos(a)))
        elif d < 2 * straight + math.pi * r:
            pts.append((1.5 + straight - (d - straight - math.pi * r), 1.5 + 2 * r))
        else:
            a = (d - 2 * straight - math.pi * r) / r
            pts.append((1.5 - r * math.sin(a), 1.5 + r + r * math.cos(a)))
    return pts
