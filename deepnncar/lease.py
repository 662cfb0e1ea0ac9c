"""One driver at a time: a lease on the car's controls (docs/web.md, docs/client.md).

Pure: the caller passes the clock in. A holder keeps the lease by refreshing it (every command is a refresh, so
commands double as heartbeats); it ends when the holder releases it or stays silent for `timeout_s`. Until then,
nobody else can take it. The link actor holds one lease for all its command sources (desk clients and the web
actor); the web actor holds another among its browsers.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import Generic, TypeVar

H = TypeVar("H", bound=Hashable)  # who may hold it: a session id


@dataclass
class Lease(Generic[H]):
    timeout_s: float
    _holder: H | None = None
    _last_heard: float = 0.0

    def __post_init__(self) -> None:
        if not self.timeout_s > 0.0:
            raise ValueError(f"lease timeout must be > 0, got {self.timeout_s}")

    def holder(self, now: float) -> H | None:
        """Who holds the lease now; None when nobody does (never taken, released, or the holder went silent)."""
        if self._holder is not None and now - self._last_heard >= self.timeout_s:
            self._holder = None
        return self._holder

    def held_by(self, who: H, now: float) -> bool:
        return self.holder(now) == who

    def acquire(self, who: H, now: float) -> bool:
        """Take the lease if it is free, or refresh it if `who` holds it. False: somebody else holds it."""
        current = self.holder(now)
        if current is not None and current != who:
            return False
        self._holder, self._last_heard = who, now
        return True

    def refresh(self, who: H, now: float) -> bool:
        """Keep a lease `who` holds; never takes a free one."""
        if not self.held_by(who, now):
            return False
        self._last_heard = now
        return True

    def release(self, who: H, now: float) -> bool:
        """Let go; only the holder can. True when `who` held it."""
        if not self.held_by(who, now):
            return False
        self._holder = None
        return True
