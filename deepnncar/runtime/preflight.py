"""`deepnncar up`'s pre-flight check of the run's files (the track or the camera, the model, the Q-table: what the
actors will open), run in a short-lived child before any actor starts, so a bad file fails in one line and SciPy,
onnxruntime and the Q-table never stay resident in the supervisor.

The child is forked from the zygote (docs/architecture.md, "Process start"), which has numpy, OpenCV and the actor
modules loaded already, or, with `runtime.process_start: spawn`, is `python -m deepnncar.runtime.preflight` reading
the config's JSON on stdin. Either way it prints the first problem as one line on its output and exits 2, or exits
0 in silence."""

from __future__ import annotations

import sys

from deepnncar.config import Config
from deepnncar.errors import EXIT_USER_ERROR, UserError
from deepnncar.runtime.process_config import actors_for


def check_run_files(cfg: Config) -> str | None:
    """Run this run's actors' pre-flight checks; the first problem as one line, or None."""
    try:
        for spec in actors_for(cfg):
            for check in spec.preflight:
                check(cfg)
    except UserError as exc:
        return str(exc)
    return None


def main(argv: list[str] | None = None) -> int:
    """argv: [the config's JSON] (forked from the zygote), or nothing, the JSON then on stdin (spawned: a config can
    hold the web dashboard's token, which a command line would show to every user)."""
    args = sys.argv[1:] if argv is None else argv
    cfg_json = args[0] if args else sys.stdin.read()
    problem = check_run_files(Config.model_validate_json(cfg_json))
    if problem is None:
        return 0
    print(problem, flush=True)
    return EXIT_USER_ERROR


if __name__ == "__main__":
    sys.exit(main())
