"""`deepnncar fog --listen tcp://ADDR:PORT --keys DIR`: run on a fog device; hosts the offloaded RL task.

By default the command is a small supervisor: the server runs in a child process, which is restarted with backoff
when it crashes (`deepnncar.resources.fog_server.supervise`); a user error (exit 2) is not retried. `--no-restart`
serves in this process, for a service manager that restarts it itself (scripts/deepnncar-fog.service).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from deepnncar.commands.common import add_config_options, config_from_args


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("fog", help="run the offloaded RL task on a fog device (CurveZMQ)")
    p.add_argument("--listen", required=True, help="tcp://ADDR:PORT: RL on PORT, control/ping on PORT + 1")
    p.add_argument("--keys", type=Path, default=Path("keys"), help="key directory from `deepnncar keys`")
    p.add_argument("--key-name", default="fog", help="this device's key pair in the key directory (NAME.key_secret)")
    p.add_argument(
        "--no-restart",
        action="store_true",
        help="serve in this process and do not restart it on a crash (e.g. under systemd's Restart=)",
    )
    add_config_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from deepnncar.actors.base import make_logger
    from deepnncar.resources.fog_link import fog_addresses
    from deepnncar.resources.fog_server import FogServer

    fog_addresses(args.listen)  # a bad address fails here, in one line
    cfg = config_from_args(args, {})
    log = make_logger("fog")
    if not args.no_restart:
        from deepnncar.resources.fog_server import supervise

        return supervise([sys.executable, "-m", "deepnncar.cli", *child_args(args)], log)
    stop = {"now": False}

    def request_stop(_signum: int, _frame: object) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    server = None
    try:  # tcp links only, so no runtime directory (a killed server would leave it behind)
        server = FogServer(cfg, None, args.listen, args.keys, log, args.key_name)
        decide, control = server.addresses
        print(f"deepnncar fog: pid {os.getpid()} serving RL on {decide}, control on {control}", flush=True)
        server.run(lambda: stop["now"])
        print(f"deepnncar fog: served {server.served} RL decisions", file=sys.stderr)
    finally:
        if server is not None:
            server.close()
    return 0


def child_args(args: argparse.Namespace) -> list[str]:
    """The same `deepnncar fog` command line, serving in the child itself."""
    out = ["fog", "--listen", args.listen, "--keys", str(args.keys), "--key-name", args.key_name, "--no-restart"]
    if args.config is not None:
        out += ["--config", str(args.config)]
    for item in args.set:
        out += ["--set", item]
    if args.hal is not None:
        out += ["--hal", args.hal]
    if args.seed is not None:
        out += ["--seed", str(args.seed)]
    return out
