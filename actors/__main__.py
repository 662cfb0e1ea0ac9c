"""Entry point of one actor process: `python -m deepnncar.actors NAME --runtime-dir DIR`."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from deepnncar.errors import EXIT_USER_ERROR, UserError
from deepnncar.runtime.gc_watch import GcWatch
from deepnncar.runtime.process_config import ACTORS_BY_NAME
from deepnncar.runtime.process_start import die_with_parent

from .base import open_context


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deepnncar.actors")
    parser.add_argument("name", choices=sorted(ACTORS_BY_NAME))
    parser.add_argument("--runtime-dir", type=Path, required=True)
    args = parser.parse_args(argv)
    die_with_parent()
    spec = ACTORS_BY_NAME[args.name]
    module = importlib.import_module(f"deepnncar.actors.{spec.module}")
    ctx = open_context(args.name, args.runtime_dir)
    gc_watch = GcWatch(ctx.log)  # long collector pauses in the actors' log, against a run's missed deadlines
    try:
        module.main(ctx)
    except UserError as exc:
        print(f"deepnncar {args.name}: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        pass
    finally:
        gc_watch.close()
        ctx.bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
