"""The world: tachometer, laps, out-of-track with respawn, stall intervention, clock, thermal."""

from __future__ import annotations

import itertools
import math

import pytest
from sim_shapes import stadium

from deepnncar.paths import tracks_dir
from deepnncar.sim.expert import PurePursuitExpert
from deepnncar.sim.params import SimParams
from deepnncar.sim.track import Track, load_track
from deepnncar.sim.world import World


@pytest.fixture(scope="module")
def track() -> Track:
    return Track.build("stadium", 0.70, 0.05, (8.0, 5.0), stadium(), 0)


def test_pulses_per_wheel_revolution(track: Track) -> None:
    w = World(track, SimParams(), seed=0, t0_us=1_000_000)
    w.apply_pwm(15.0, 15.70)  # 1 m/s
    w.step(3.0)
    speed = w.truth().speed_mps  # 1 m/s at the nominal 8.4 V; this run's pack voltage scales it
    d0 = w.truth().distance_m
    ticks: list[int] = []
    for _ in range(60):
        ticks += w.step(1 / 30)
    travelled = w.truth().distance_m - d0
    per = 0.0800 * math.pi
    assert abs(len(ticks) - travelled / per) <= 1.0
    gaps = [b - a for a, b in itertools.pairwise(ticks)]
    assert all(g == pytest.approx(per / speed * 1e6, rel=0.01) for g in gaps)  # µs between pulses
    assert all(1_000_000 + 3_000_000 <= t <= w.time_us for t in ticks)


def test_clock_starts_at_t0_and_advances(track: Track) -> None:
    w = World(track, SimParams(), seed=0, t0_us=5_000_000)
    assert w.time_us == 5_000_000
    w.step(0.0333)
    assert w.time_us == 5_033_300
    assert w.truth().time_s == pytest.approx(5.0333)


def test_laps_counted_once_per_pass(track: Track) -> None:
    w = World(track, SimParams(), seed=0)
    expert = PurePursuitExpert(w.track)
    w.apply_pwm(15.0, 15.62)
    laps_seen = []
    for _ in range(int(2.3 * track.length_m / 0.65 * 30) + 60):
        w.apply_pwm(expert.steering_duty(w.truth()), 15.62)
        w.step(1 / 30)
        laps_seen.append(w.truth().laps)
    assert laps_seen[-1] == 2
    assert laps_seen == sorted(laps_seen)  # never double counts or goes back
    assert w.truth().out_of_track == 0


def test_lap_not_double_counted_when_hovering_at_line(track: Track) -> None:
    w = World(track, SimParams(), seed=0)
    w.reset(track.length_m - 0.1)
    w.apply_pwm(15.0, 15.60)
    while w.truth().laps == 0:
        w.step(0.01)
        assert w.time_s < 5.0
    # progress wobbling back and forth across the line (as projection noise or a reversing car would do)
    for ds in (-0.05, 0.05, -0.08, 0.08, -0.3, 0.3):
        w._advance(ds)
    assert w.truth().laps == 1


def test_out_of_track_counts_and_respawns(track: Track) -> None:
    w = World(track, SimParams(), seed=0)
    w.reset(0.5)
    w.apply_pwm(20.0, 15.62)  # full right on the straight: leaves the lane
    for _ in range(60):
        w.step(1 / 30)
        if w.truth().out_of_track:
            break
    t = w.truth()
    assert t.out_of_track == 1
    assert abs(t.lateral_offset_m) < 0.05  # back on the centerline
    _x, _y, heading = track.pose_at(t.s)
    assert math.cos(t.heading - heading) > 0.99  # facing along the track
    w.apply_pwm(15.0, 15.62)
    w.step(1.0)  # the run goes on
    assert w.truth().speed_mps > 0.5 and w.truth().out_of_track == 1


def test_stall_at_neutral_brings_the_supervisor(track: Track) -> None:
    w = World(track, SimParams(), seed=0)
    w.reset(0.5)
    w.apply_pwm(15.0, 15.0)
    w.step(4.9)  # 3 s grace for ESC arming + 2 s stall timeout not yet over
    assert w.truth().interventions == 0
    w.step(0.2)
    t = w.truth()
    assert t.interventions == 1 and t.out_of_track == 0
    assert t.s == pytest.approx(0.5 + SimParams().world.respawn_ahead_m, abs=0.01)
    w.apply_pwm(15.0, 15.62)
    w.step(3.0)
    w.apply_pwm(15.0, 15.0)  # STOP while moving: stall after the timeout
    w.step(1.5)
    assert w.truth().interventions == 1
    w.step(1.5)
    assert w.truth().interventions == 2


def test_thermal_follows_cpu_load(track: Track) -> None:
    params = SimParams.model_validate({"thermal": {"time_scale": 100.0}})
    w = World(track, params, seed=0)
    assert w.temperature_c == pytest.approx(params.thermal.steady_state_c(0.0))
    w.set_cpu_load(1.0)
    w.step(60.0)  # 6000 s of thermal time, about 14 time constants
    assert w.truth().temperature_c == pytest.approx(params.thermal.steady_state_c(1.0), abs=0.1)


def test_truth_fields_on_shipped_track() -> None:
    w = World(load_track(tracks_dir() / "track1.yaml"), SimParams(), seed=0)
    t = w.truth()
    assert t.s == 0.0 and t.laps == 0 and t.speed_mps == 0.0
    assert t.segment in ("straight", "near_curve", "in_curve")
    assert t.lateral_offset_m == 0.0


def test_battery_charge_is_drawn_per_run_within_its_range(track: Track) -> None:
    params = SimParams()
    lo, hi = params.vehicle.battery_v_range
    volts = [World(track, params, seed=seed).vehicle.state.battery_v for seed in range(8)]
    assert all(lo <= v <= hi for v in volts)
    assert len(set(volts)) == len(volts)  # differs from seed to seed
    assert World(track, params, seed=3).vehicle.state.battery_v == volts[3]  # and repeats with the seed


def test_camera_shows_the_car_as_it_was_frame_age_ago(track: Track) -> None:
    params = SimParams()
    params.world.frame_age_model, params.world.frame_age_s = "constant", 0.1
    w = World(track, params, seed=0)
    w.apply_pwm(15.0, 15.70)
    w.step(2.0)
    before = w.vehicle.state.x, w.vehicle.state.y
    w.step(0.1)
    pose = w.camera_pose()
    assert w.time_us - pose.time_us == pytest.approx(100_000, abs=5_000)  # one physics sub-step of slack
    assert (pose.x, pose.y) == pytest.approx(before, abs=0.006)
    assert math.dist((pose.x, pose.y), (w.vehicle.state.x, w.vehicle.state.y)) > 0.08  # ~0.1 m at ~1 m/s
    w.reset()  # the supervisor lifting the car is seen at once: no pose from before the reset
    assert w.camera_pose().time_us == w.time_us


def test_prepare_camera_builds_the_renderer_and_changes_no_frame(track: Track) -> None:
    frames = []
    for prepare in (False, True):
        w = World(track, SimParams(), seed=3)
        if prepare:
            w.prepare_camera()
            assert w._renderer is not None
        w.apply_pwm(15.0, 15.70)
        w.step(0.5)
        frames.append([w.render(), w.render()])
    assert all((a == b).all() for a, b in zip(frames[0], frames[1], strict=True))
