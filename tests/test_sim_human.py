"""The person at the desk client who drives the data collection: reaction delay, stick noise, dead zone, speed."""

from __future__ import annotations

import numpy as np
import pytest

from deepnncar.paths import tracks_dir
from deepnncar.sim.expert import ExpertParams, PurePursuitExpert
from deepnncar.sim.human import HumanDriver, HumanParams
from deepnncar.sim.params import SimParams
from deepnncar.sim.track import load_track
from deepnncar.sim.world import World

DT = 1.0 / 30.0


def drive(params: HumanParams, frames: int, seed: int = 0):
    """Drive track 1 with the human; returns (truths, the human's steering, the human's speed requests)."""
    track = load_track(tracks_dir() / "track1.yaml")
    world = World(track, SimParams(), seed=0)
    human = HumanDriver(track, params, ExpertParams(), (0.25, 0.65), (10.0, 20.0), np.random.default_rng(seed))
    truths, steer, speed = [], [], []
    for _ in range(frames):
        truth = world.truth()
        truths.append(truth)
        steer.append(human.steering_duty(truth, DT))
        speed.append(human.speed_mps(truth.time_s, DT))
        world.apply_pwm(steer[-1], 15.61)
        world.step(DT)
    return track, truths, np.array(steer), np.array(speed)


def test_the_person_acts_on_what_they_saw_reaction_time_ago() -> None:
    exact = HumanParams(
        reaction_s=0.3, hand_lag_s=0.0, stick_noise_duty=0.0, deadzone=0.0, anticipation=False, line_wander_m=0.0
    )
    track, truths, steer, _ = drive(exact, 150)
    aim = PurePursuitExpert(track, ExpertParams(lookahead_m=exact.lookahead_m, lookahead_gain_s=exact.lookahead_gain_s))
    delay = round(0.3 / DT)  # 9 frames
    stale = np.array([aim.steering_duty(truths[k - delay]) for k in range(delay, len(truths))])
    now = np.array([aim.steering_duty(truths[k]) for k in range(delay, len(truths))])
    assert steer[delay:] == pytest.approx(stale, abs=1e-9)
    assert np.abs(steer[delay:] - now).max() > 0.2  # and that is not what a ground-truth expert would do now


def best_lag_frames(steer: np.ndarray, ideal: np.ndarray, max_lag: int = 20) -> int:
    mse = [np.mean((steer[k:] - ideal[: len(ideal) - k]) ** 2) for k in range(max_lag + 1)]
    return int(np.argmin(mse))


def test_anticipation_cancels_most_of_the_persons_delay() -> None:
    clean = {"reaction_s": 0.35, "stick_noise_duty": 0.0, "deadzone": 0.0, "line_wander_m": 0.0}
    lags = {}
    for anticipate in (False, True):
        params = HumanParams(**clean, anticipation=anticipate)
        track, truths, steer, _ = drive(params, 600)
        aim = PurePursuitExpert(
            track, ExpertParams(lookahead_m=params.lookahead_m, lookahead_gain_s=params.lookahead_gain_s)
        )
        ideal = np.array([aim.steering_duty(t) for t in truths])
        lags[anticipate] = best_lag_frames(steer[60:], ideal[60:])
    assert lags[False] >= round(0.35 / DT)  # steers for where the car was: reaction time and thumb lag late
    assert lags[True] <= round(0.12 / DT)  # the internal model carries the view to now


def test_the_prediction_dead_reckons_the_seen_state_with_the_sticks_commands() -> None:
    track = load_track(tracks_dir() / "track1.yaml")
    params = HumanParams(reaction_s=0.3, hand_lag_s=0.1)
    human = HumanDriver(track, params, ExpertParams(), (0.25, 0.65), (10.0, 20.0), np.random.default_rng(0))
    world = World(track, SimParams(), seed=0)
    seen = world.truth()
    seen = type(seen)(**{**seen.__dict__, "speed_mps": 0.5, "time_s": 1.0})
    human._issued.extend([(1.0, 15.0), (1.2, 15.0)])  # straight ahead since the view
    ahead = human._predicted(seen, now_s=1.3)  # carried to now + hand lag = 1.4 s: 0.4 s at 0.5 m/s
    assert np.hypot(ahead.x - seen.x, ahead.y - seen.y) == pytest.approx(0.2, abs=1e-9)
    assert ahead.heading == pytest.approx(seen.heading)
    human._issued.clear()
    human._issued.append((1.0, 20.0))  # full right since the view: the heading turns clockwise
    turned = human._predicted(seen, now_s=1.3)
    yaw = -0.5 * np.tan(np.radians(ExpertParams().vehicle.max_steer_deg)) / ExpertParams().vehicle.wheelbase_m
    assert turned.heading - seen.heading == pytest.approx(yaw * 0.4, rel=1e-9)


def test_the_persons_line_wanders_within_the_lane() -> None:
    quiet = {"stick_noise_duty": 0.0, "deadzone": 0.0}
    offsets = {}
    for wander in (0.0, 0.08):
        _, truths, _, _ = drive(HumanParams(**quiet, line_wander_m=wander), 900, seed=3)
        offsets[wander] = np.array([t.lateral_offset_m for t in truths[60:]])
    assert np.sqrt(np.mean(offsets[0.08] ** 2)) > 1.3 * np.sqrt(np.mean(offsets[0.0] ** 2))
    assert np.abs(offsets[0.08]).max() < 0.3  # still between the tapes (0.35 m from the centreline)


def test_the_aim_point_moves_with_the_line() -> None:
    track = load_track(tracks_dir() / "track1.yaml")
    world = World(track, SimParams(), seed=0)
    aim = PurePursuitExpert(track, ExpertParams())
    truth = world.truth()
    assert aim.steering_deg(truth, 0.1) < aim.steering_deg(truth, 0.0) < aim.steering_deg(truth, -0.1)  # + = right


def test_the_stick_wobbles_around_the_intended_position() -> None:
    *_, steer, _ = drive(HumanParams(deadzone=0.0), 60)
    *_, steer_clean, _ = drive(HumanParams(deadzone=0.0, stick_noise_duty=0.0), 60)
    wobble = steer - steer_clean  # the paths part slowly: over the first 2 s the difference is mostly the wobble
    assert 0.1 < np.std(wobble) < 1.5
    assert steer.min() >= 10.0 and steer.max() <= 20.0


def test_small_deflections_read_zero_in_the_dead_zone() -> None:
    _, _, steer, _ = drive(HumanParams(deadzone=0.3, stick_noise_duty=0.0), 200)
    centred = np.isclose(steer, 15.0)
    assert centred.any()
    assert np.all(centred | (np.abs(steer - 15.0) >= 0.3 * 5.0 - 1e-9))


def test_the_trigger_is_uneven_within_the_speed_range() -> None:
    _, _, _, speed = drive(HumanParams(), 900)
    assert speed.min() >= 0.25 and speed.max() <= 0.65
    assert np.std(np.diff(speed)) > 0.0  # it wobbles frame to frame, not only at the target changes
    assert len(np.unique(np.round(speed, 3))) > 50


def test_collect_with_the_human_records_the_stick_as_label(tmp_path) -> None:
    from deepnncar.lec.collect import collect
    from deepnncar.lec.dataset import read_dataset

    n = collect([tracks_dir() / "track1.yaml"], 90, tmp_path / "d", seed=2, progress=False, log=lambda _s: None)
    assert n == 90
    records = read_dataset(tmp_path / "d")
    assert all(r.extra["driver"] == "human" and not r.extra["perturbed"] for r in records)
    assert all(r.extra["applied_steering_duty"] == r.steering_duty for r in records)
    assert len({round(r.throttle_duty, 5) for r in records}) > 10  # uneven speed


def test_collect_rejects_an_unknown_driver(tmp_path) -> None:
    from deepnncar.errors import UserError
    from deepnncar.lec.collect import collect

    with pytest.raises(UserError, match="--driver"):
        collect([tracks_dir() / "track1.yaml"], 10, tmp_path / "d", driver="robot", progress=False)
