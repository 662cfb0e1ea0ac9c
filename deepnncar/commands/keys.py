"""`deepnncar keys --out DIR`: the CurveZMQ key pairs of the car and its fog devices, and the fog allow-list."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("keys", help="make CurveZMQ key pairs for the car and its fog devices")
    p.add_argument("--out", type=Path, default=Path("keys"), help="key directory (default: keys)")
    p.add_argument(
        "--fog",
        action="append",
        default=None,
        metavar="NAME",
        help="a fog device key pair NAME.key(_secret) (repeatable; default: one shared 'fog' pair)",
    )
    p.add_argument("--force", action="store_true", help="replace existing key pairs")
    p.set_defaults(func=run)


def make_keys(out: Path, fog_names: list[str], force: bool = False) -> list[Path]:
    """Write car.key(_secret), NAME.key(_secret) per fog device, and clients/car.key; returns the files written."""
    from deepnncar.errors import UserError
    from deepnncar.messaging.curve import generate_keypair
    from deepnncar.resources.fog_link import CAR_KEY, CLIENTS_DIR

    names = [CAR_KEY, *fog_names]
    if len(set(names)) != len(names):
        raise UserError("--fog", f"key names must be distinct and not {CAR_KEY!r}")
    existing = [out / f"{n}.key_secret" for n in names if (out / f"{n}.key_secret").exists()]
    if existing and not force:
        raise UserError(str(existing[0]), "exists; pass --force to replace the key pairs")
    written: list[Path] = []
    for name in names:
        written.extend(generate_keypair(out, name))
    clients = out / CLIENTS_DIR
    clients.mkdir(exist_ok=True)
    allowed = clients / f"{CAR_KEY}.key"
    tmp = clients / f".{CAR_KEY}.key.tmp"
    shutil.copyfile(out / f"{CAR_KEY}.key", tmp)
    tmp.replace(allowed)
    written.append(allowed)
    return written


def run(args: argparse.Namespace) -> int:
    files = make_keys(args.out, args.fog or ["fog"], args.force)
    for path in files:
        print(path)
    print("copy NAME.key_secret and clients/ to each fog device; keep car.key_secret on the car (mode 0600)")
    return 0
