"""The command line: bad input is one line on stderr, exit code 2, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def deepnncar(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "deepnncar.cli", *args], capture_output=True, text=True, timeout=120, cwd=cwd
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["up", "--speed", "fast"], "--speed"),
        (["up", "--strategy", "magic"], "--strategy"),
        (["up", "--laps", "0"], "--laps"),
        (["up", "--track", "track9"], "track track9: not found"),
        (["up", "--set", "run.speed_mps=9"], "key run.speed_mps"),
        (["up", "--set", "nonsense"], "--set: expected KEY=VALUE"),
        (["up", "--config", "/nonexistent/x.yaml"], "/nonexistent/x.yaml: no such file"),
        (["up", "--hal", "car", "--hold-pipeline-time"], "--hold-pipeline-time: only with the simulated HAL"),
        (["up", "--set", "lockstep.pipeline_time=sometimes"], "key lockstep.pipeline_time"),
        (["eval", "--strategy", "cv,bogus", "--out", "d"], "unknown bogus"),
        (["eval", "--speed", "0.25,abc", "--out", "d"], "--speed"),
        (["eval", "--speed", "1.5", "--out", "d"], "outside (0, 1]"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_arguments(args: list[str], needle: str, tmp_path: Path) -> None:
    result = deepnncar(*args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert needle in lines[0]
    assert "Traceback" not in result.stderr


def test_bad_track_file_is_one_line(tmp_path: Path) -> None:
    track = tmp_path / "t.yaml"
    track.write_text(
        "name: t\nlane_width: 0.7\nline_width: 0.05\ntarp: [3.05, 3.66]\nstart: 0\n"
        "centerline: [[0.2, 0.2], [9.0, 0.2], [9.0, 3.0], [0.2, 3.0]]\n"
    )
    result = deepnncar("up", "--track", str(track), "--duration", "1", cwd=tmp_path)
    assert result.returncode == 2
    assert str(track) in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_unwritable_report_fails_before_the_run(tmp_path: Path) -> None:
    result = deepnncar("up", "--duration", "1", "--report", str(tmp_path / "missing" / "r.json"), cwd=tmp_path)
    assert result.returncode == 2
    assert "folder does not exist" in result.stderr


def test_eval_writes_results_and_a_table(tmp_path: Path) -> None:
    import json

    result = deepnncar(
        "eval",
        "--strategy",
        "cv",
        "--speed",
        "0.45,0.55",
        "--track",
        "track1",
        "--laps",
        "1",
        "--out",
        "d",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    rows = json.loads((tmp_path / "d" / "results.json").read_text())
    assert [(r["strategy"], r["speed"], r["track"]) for r in rows] == [("cv", 0.45, "track1"), ("cv", 0.55, "track1")]
    for row in rows:
        assert row["laps"] == 1
        assert {"out_of_track", "mean_speed_mps", "steering_rate_rms"} <= set(row)
        # the car drove a lap below its set speed: with the camera matched to the real car's, the lane detector
        # sometimes sees no lane and stops, and the supervisor's stall interventions cost time (docs/simulator.md)
        assert 0.15 < row["mean_speed_mps"] < row["speed"]
    assert "strategy" in result.stdout and "results.json" in result.stdout


def test_a_named_command_builds_only_its_own_parser() -> None:
    """`deepnncar up` imports no other command's module (start-up, docs/results.md issue 13); every module's
    sub-command is the name `command_module` maps back to it, so each command still finds its parser."""
    from deepnncar import cli

    full = cli.build_parser()
    commands = next(a for a in full._actions if a.dest == "command").choices
    assert {cli.command_module(c) for c in commands} == set(cli.COMMAND_MODULES)
    for command in commands:
        only = cli.build_parser(command)
        assert list(next(a for a in only._actions if a.dest == "command").choices) == [command]
    assert cli.command_module("frobnicate") is None
    probe = (
        "import sys; from deepnncar import cli; cli.build_parser('up');"
        "print(sorted(m for m in sys.modules if m.startswith('deepnncar.commands.')))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "['deepnncar.commands.common', 'deepnncar.commands.up']"
