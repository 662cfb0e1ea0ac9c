"""The world's calibration script (scripts/fit_world.py): what it fits, against what, and how it scores."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from script_module import load_script

from deepnncar.config import load_config, resolve_track
from deepnncar.errors import UserError
from deepnncar.paths import project_root
from deepnncar.report.paper import PAPER_CURVED_OOT, PAPER_SPEEDS_MPS, PAPER_TRACK1_OOT


@pytest.fixture(scope="module")
def fit():
    return load_script("fit_world")


def rows_matching_paper(scale: float = 1.0, bump: int = 0) -> list[dict]:
    rows = []
    for seed in (0, 1, 2):
        for s in ("cv", "lec"):
            for i, v in enumerate(PAPER_SPEEDS_MPS):
                rows.append(
                    {
                        "strategy": s,
                        "speed": v,
                        "seed": seed,
                        "out_of_track": PAPER_TRACK1_OOT[s][i] * scale + (bump if seed == 0 else 0),
                        "curved": PAPER_CURVED_OOT[s][i] * scale,
                        "mean_speed_mps": v,
                    }
                )
    return rows


def test_only_the_two_baselines_and_at_most_three_physical_parameters(fit) -> None:
    assert fit.STRATEGIES == ("cv", "lec")  # fw, dw and simplex never enter the fit
    assert len(fit.FREE_PARAMETERS) + len(fit.OPTIONAL_PARAMETERS) <= 3
    cfg = load_config()
    for p in (*fit.FREE_PARAMETERS, *fit.OPTIONAL_PARAMETERS):  # real config keys, coarse grids inside the bounds
        section = cfg
        for part in p.key.split("."):
            section = getattr(section, part)
        assert isinstance(section, {"number": float, "integer": int, "choice": str}[p.kind])
        assert p.coarse and all(p.admits(v) for v in p.coarse)
        allowed = p.bounds if p.kind == "choice" else p.bounds[:2]
        for value in allowed:  # every value the fit may choose is one the config takes
            assert load_config(overrides={p.key: value}) is not None


def test_the_papers_own_figures_meet_the_goal(fit) -> None:
    table = fit.cell_table(rows_matching_paper(), laps=10)
    assert all(c["residual"] == 0 and c["curved_residual"] == 0 for s in fit.STRATEGIES for c in table[s])
    assert fit.objective(table, 0.5) == 0
    assert fit.goal(table)["met"]


def test_residuals_are_means_over_seeds_scaled_to_ten_laps(fit) -> None:
    table = fit.cell_table(rows_matching_paper(scale=0.5, bump=3), laps=5)  # 5-lap runs: counts double
    cell = table["cv"][0]
    assert cell["overall"] == pytest.approx(2 + 3 * 2 / 3)  # seed 0 has 3 more in 5 laps = 6 per 10 laps
    assert cell["overall_min"] == 2 and cell["overall_max"] == 8
    assert cell["residual"] == pytest.approx(2.0)


def test_a_flat_curve_misses_the_goal(fit) -> None:
    rows = [
        {"strategy": s, "speed": v, "seed": 0, "out_of_track": 6, "curved": 4, "mean_speed_mps": v}
        for s in ("cv", "lec")
        for v in PAPER_SPEEDS_MPS
    ]
    g = fit.goal(fit.cell_table(rows, laps=10))
    assert g["rise_0.65_minus_0.25"] == {"cv": 0, "lec": 0}
    assert not g["met"]


# Options added after docs/fit/fit.json was made, with the value that leaves the fit's world as it was
# (docs/simulator.md "Sixth pass": clip_order before_blur is the render the fifth pass ran, byte for byte).
ADDED_SINCE_THE_FIT = (("render", "clip_order", "before_blur"),)


def test_the_config_freezes_the_world_the_committed_fit_ran_on() -> None:
    """Issue 12 compares the blended strategies on this world: its parameters and the LEC are the fit's."""
    import hashlib
    import json

    fit_json = json.loads((project_root() / "docs" / "fit" / "fit.json").read_text())
    world = fit_json["world"]
    cfg = load_config()
    sim = json.loads(cfg.sim.model_dump_json())
    for section, name, old_world in ADDED_SINCE_THE_FIT:  # at the value that renders the fit's world, then dropped
        assert name not in world["sim"][section]
        assert sim[section].pop(name) == old_world
    assert sim == world["sim"]
    assert Path(cfg.lec.model).resolve() == (project_root() / world["lec_model"]).resolve()
    assert hashlib.sha256((project_root() / cfg.lec.model).read_bytes()).hexdigest() == world["lec_onnx_sha256"]
    track = project_root() / world["track"]  # the track the fit ran on is the one track1 names now
    assert track.resolve() == Path(resolve_track("track1")).resolve()
    assert hashlib.sha256(track.read_bytes()).hexdigest() == world["track_sha256"]
    for key, value in fit_json["fitted"].items():  # the fitted values are written in the config, not only defaults
        section, name = key.split(".")[1:]
        assert getattr(getattr(cfg.sim, section), name) == value


def test_the_fit_frees_exactly_the_camera_paths_two_unknowns(fit) -> None:
    """Fifth pass (docs/simulator.md): the camera path (a thread, queue and buffer actor, or the pipeline's loop
    reading the camera) and the driver buffers that refill (4, or 5 with OpenCV 3's copy-and-requeue) are free; the
    third pass's constant frame age is free again only when named with --grid; nothing else can be."""
    assert load_config().sim.world.frame_age_model == "capture_queue"
    free = [(p.key, p.kind, p.bounds) for p in fit.FREE_PARAMETERS]
    assert free == [
        ("sim.world.capture_path", "choice", ("direct", "actors")),
        ("sim.world.capture_buffers", "integer", (4, 5)),
    ]
    grids = {p.key: p.coarse for p in fit.set_grids(["sim.world.frame_age_s=0.2,0.3", "sim.world.capture_buffers=5"])}
    assert grids == {
        "sim.world.capture_path": ("direct", "actors"),
        "sim.world.capture_buffers": (5,),
        "sim.world.frame_age_s": (0.2, 0.3),
    }
    assert isinstance(grids["sim.world.capture_buffers"][0], int)  # the config's integer, not 5.0
    assert [p.coarse for p in fit.FREE_PARAMETERS] == [("direct", "actors"), (4, 5)]  # a new tuple, not the module's
    for bad, message in (
        ("sim.render.glare_gain=1.0", "not a free parameter"),
        ("sim.world.capture_buffers=3", "within"),  # the driver grants the 4 OpenCV asks for
        ("sim.world.capture_buffers=4.5", "not an integer"),
        ("sim.world.capture_path=gstreamer", "within"),
    ):
        with pytest.raises(UserError, match=message):
            fit.set_grids([bad])


def test_a_bad_grid_is_one_line_and_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "fit"
    proc = subprocess.run(
        [
            sys.executable,
            str(project_root() / "scripts" / "fit_world.py"),
            "--out",
            str(out),
            "--grid",
            "sim.world.capture_buffers=3",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "--grid sim.world.capture_buffers: values must lie within (4, 5)"
    assert not out.exists()  # nothing written before the input was checked


def test_a_fit_never_repeats_a_run_it_has_or_is_given(fit, tmp_path: Path) -> None:
    """The final evaluation takes the coarse stage's runs at the same values, seed and laps, and --reuse's runs of
    --reuse-strategies; only the missing runs go to the pool."""
    import argparse
    from concurrent.futures import Future

    submitted: list[tuple[str, float, int]] = []

    class Pool:
        def submit(self, _fn, _overrides, strategy: str, speed: float, seed: int, laps: int) -> Future:
            submitted.append((strategy, speed, seed))
            done: Future = Future()
            row = {"strategy": strategy, "speed": speed, "seed": seed, "laps": laps, "out_of_track": 1, "curved": 0}
            done.set_result({**row, "mean_speed_mps": speed, "interventions": 0})
            return done

    given = tmp_path / "given.jsonl"
    old = {"sim.world.capture_path": "actors", "sim.world.capture_buffers": 4}
    lines = [
        {"values": old, "strategy": s, "speed": v, "seed": 1, "laps": 10, "out_of_track": 9, "curved": 0}
        for s in ("cv", "lec")
        for v in PAPER_SPEEDS_MPS
    ]
    given.write_text("".join(json.dumps({**r, "mean_speed_mps": 0.3, "interventions": 0}) + "\n" for r in lines))
    args = argparse.Namespace(
        set=None, out=tmp_path, reuse=given, reuse_strategies=["cv"], curved_weight=0.5, max_minutes=60.0
    )
    f = fit.Fit(args, Pool())
    f.evaluate(("direct", 4), [0], 10, "coarse")
    assert len(submitted) == 10
    submitted.clear()
    final = f.evaluate(("direct", 4), [0, 1], 10, "final")
    assert sorted(submitted) == sorted((s, v, 1) for s in ("cv", "lec") for v in PAPER_SPEEDS_MPS)  # seed 1 only
    assert len(final["runs"]) == 20
    submitted.clear()
    f.evaluate(("actors", 4), [1], 10, "coarse")  # the given runs: cv's taken, lec's (not in --reuse-strategies) run
    assert sorted(submitted) == sorted(("lec", v, 1) for v in PAPER_SPEEDS_MPS)


def test_set_lec_model_reaches_the_workers_lec(fit, tmp_path: Path) -> None:
    """`--set lec.model=...` loads that model in every worker (it used to load the default config's), and each LEC
    run records the sha256 of the file its worker loaded."""
    import hashlib
    import shutil

    shipped = project_root() / load_config().lec.model
    other = tmp_path / "candidate.onnx"
    shutil.copy(shipped, other)
    shutil.copy(shipped.with_suffix(".json"), other.with_suffix(".json"))
    fit._init_worker({"lec.model": str(other)})
    try:
        assert Path(fit._LEC.path) == other
        assert fit._lec_sha256() == hashlib.sha256(other.read_bytes()).hexdigest()
        fit._init_worker()
        assert Path(fit._LEC.path).resolve() == shipped.resolve()
    finally:
        fit._LEC = None
