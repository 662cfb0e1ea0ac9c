"""Probe (foot7, not committed): count, per process, the blocking zmq polls that returned ready (wake-ups) and the
cycles the DMA traced, written to $WAKE_OUT/PID.json every 100 wake-ups."""

import json
import os
import sys


def _install():
    from deepnncar.messaging import bus as b

    orig = b.poll_sockets
    counts = {"pid": 0, "wakes": 0, "polls": 0, "argv": sys.argv[:3], "sites": {}}

    def counted(sockets, timeout_ms):
        if timeout_ms != 0 and orig(sockets, 0):
            counts["immediate"] = counts.get("immediate", 0) + 1
            return orig(sockets, 0)
        ready = orig(sockets, timeout_ms)
        if counts["pid"] != os.getpid():
            counts.update(pid=os.getpid(), wakes=0, polls=0, sites={}, immediate=0)
        if timeout_ms != 0:
            counts["polls"] += 1
            if ready:
                counts["wakes"] += 1
                f = sys._getframe(1)
                site = f"{f.f_code.co_name}:{f.f_back.f_code.co_name if f.f_back else ''}"
                counts["sites"][site] = counts["sites"].get(site, 0) + 1
                if counts["wakes"] % 100 == 0:
                    with open(os.path.join(os.environ["WAKE_OUT"], f"{os.getpid()}.json"), "w") as fh:
                        json.dump(counts, fh)
        return ready

    b.poll_sockets = counted


_install()
