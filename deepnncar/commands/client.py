"""`deepnncar client --car tcp://HOST:PORT`: drive the car from the desk (needs the client extra: pygame)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from deepnncar.commands.common import positive_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "client",
        help="desk client: Xbox pad or keyboard, live view with the lane overlay, telemetry (pygame)",
        description="Connects to the car's link (CurveZMQ): commands on PORT, telemetry PORT+1, frames PORT+2. "
        "Mapping and setup: docs/client.md.",
    )
    p.add_argument("--car", required=True, help="the car's link, tcp://HOST:PORT (deepnncar up --listen)")
    p.add_argument(
        "--keys",
        type=Path,
        default=Path("~/.config/deepnncar/keys"),
        help="folder with NAME.key_secret and the car's car.key",
    )
    p.add_argument("--name", default="desk", help="this client's key pair name (default desk)")
    p.add_argument("--duration", type=positive_float, help="quit after S seconds")
    p.add_argument("--script", type=Path, help="timed input events, JSON lines (docs/client.md)")
    p.add_argument("--driver", choices=("lanes",), help="scripted driver: steer from the lane detection")
    p.add_argument("--driver-throttle", type=float, default=0.6, help="scripted driver's right trigger, 0..1")
    p.add_argument("--screenshot", type=Path, help="save the window as PNG (once, after --screenshot-at s)")
    p.add_argument("--screenshot-at", type=positive_float, help="seconds after start to save the screenshot")
    p.add_argument("--summary", type=Path, help="write what the client saw as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from deepnncar.errors import UserError

    try:
        import pygame  # noqa: F401
    except ImportError:
        raise UserError("client", "needs pygame: pip install -e '.[client]'") from None
    from deepnncar.client.app import ClientOptions, load_script, run_client
    from deepnncar.commands.common import write_json_atomic
    from deepnncar.link import SERVER_PUBLIC, link_addresses

    link_addresses(args.car)  # a bad address fails here, in one line
    keys = args.keys.expanduser()
    opts = ClientOptions(
        car=args.car,
        secret=keys / f"{args.name}.key_secret",
        car_public=keys / SERVER_PUBLIC,
        duration_s=args.duration,
        script=load_script(args.script) if args.script is not None else [],
        driver=args.driver,
        driver_throttle=args.driver_throttle,
        screenshot=args.screenshot,
        screenshot_at_s=args.screenshot_at,
    )
    seen = run_client(opts)
    print(json.dumps({k: v for k, v in seen.items() if k != "telemetry"}))
    if args.summary is not None:
        write_json_atomic(args.summary, seen)
    return 0
