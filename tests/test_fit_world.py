"""The world's calibration script (scripts/fit_world.py): what it fits, against what, and how it scores."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from deepnncar.config import load_config, resolve_track
from deepnncar.paths import project_root
from deepnncar.report.paper import PAPER_CURVED_OOT, PAPER_SPEEDS_MPS, PAPER_TRACK1_OOT


@pytest.fixture(scope="module")
def fit():
    path = project_root() / "scripts" / "fit_world.py"
    spec = importlib.util.spec_from_file_location("fit_world", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["fit_world"] = module
    spec.loader.exec_module(module)
    return module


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
        assert isinstance(section, float)
        assert all(p.bounds[0] <= v <= p.bounds[1] for v in p.coarse)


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


def test_the_config_freezes_the_world_the_committed_fit_ran_on() -> None:
    """Issue 12 compares the blended strategies on this world: its parameters and the LEC are the fit's."""
    import hashlib
    import json

    fit_json = json.loads((project_root() / "docs" / "fit" / "fit.json").read_text())
    world = fit_json["world"]
    cfg = load_config()
    assert json.loads(cfg.sim.model_dump_json()) == world["sim"]
    assert Path(cfg.lec.model).resolve() == (project_root() / world["lec_model"]).resolve()
    assert hashlib.sha256((project_root() / cfg.lec.model).read_bytes()).hexdigest() == world["lec_onnx_sha256"]
    track = project_root() / world["track"]  # the track the fit ran on is the one track1 names now
    assert track.resolve() == Path(resolve_track("track1")).resolve()
    assert hashlib.sha256(track.read_bytes()).hexdigest() == world["track_sha256"]
    for key, value in fit_json["fitted"].items():  # the fitted values are written in the config, not only defaults
        section, name = key.split(".")[1:]
        assert getattr(getattr(cfg.sim, section), name) == value


def test_no_frame_age_is_free_on_the_camera_path_world(fit) -> None:
    """The default world charges each cycle the capture queue's frame, so the fit has no frame age to choose; the
    third pass's constant frame age is free again only when named with --grid."""
    assert load_config().sim.world.frame_age_model == "capture_queue"
    assert fit.FREE_PARAMETERS == ()
    try:
        fit.set_grids(["sim.world.frame_age_s=0.2,0.3"])
        assert [(p.key, p.coarse) for p in fit.FREE_PARAMETERS] == [("sim.world.frame_age_s", (0.2, 0.3))]
        with pytest.raises(SystemExit, match="not a free parameter"):
            fit.set_grids(["sim.render.glare_gain=1.0"])
    finally:
        fit.FREE_PARAMETERS = ()  # set_grids rebinds the module's tuple; the module is shared by this file's tests
