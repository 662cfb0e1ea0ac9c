"""The frame age that the paper's car's camera path gives (deepnncar/sim/latency.py, capture_queue_frame_ages)."""

from __future__ import annotations

import numpy as np
import pytest

from deepnncar.sim.latency import capture_queue_frame_ages

PERIOD = 1.0 / 30.0


def test_a_pipeline_faster_than_the_camera_gets_fresh_frames() -> None:
    ages = capture_queue_frame_ages([0.01] * 300)
    assert ages[10:].max() <= PERIOD + 1e-9  # it waits for each new frame: never older than one frame period


@pytest.mark.parametrize("t_r", [0.085, 0.105, 0.13])
def test_a_slow_pipeline_works_on_frames_several_cycles_old(t_r: float) -> None:
    """Each read() returns the oldest of the 3 filled buffers (the 4th is the one handed out), each filled by the
    first frame after a past read; the frame then waits in the thread's hand and in the queue (one cycle each), and
    the buffer actor holds it one cycle more: 6 cycles, less the wait for the first frame after a read (< 1 period).
    """
    steady = capture_queue_frame_ages([t_r] * 300)[20:]
    assert np.all(steady <= 6 * t_r + 1e-9) and np.all(steady > 6 * t_r - PERIOD)
    without = capture_queue_frame_ages([t_r] * 300, buffer_actor=False)[20:]
    assert np.all(without <= 5 * t_r + 1e-9) and np.all(without > 5 * t_r - PERIOD)


@pytest.mark.parametrize("n_buffers", [4, 5])
@pytest.mark.parametrize("t_r", [0.06, 0.085, 0.13])
def test_a_loop_that_reads_the_camera_itself_works_on_the_oldest_filled_buffer(n_buffers: int, t_r: float) -> None:
    """camera_thread False (sim.world.capture_path direct, docs/simulator.md "Fifth pass"): no thread, no one-slot
    queue, no buffer actor. Each read() gives back the buffer it handed out last time and dequeues the oldest of the
    n - 1 filled ones, each filled by the first frame after a past read: n - 1 cycles, less that wait (< 1 period);
    the camera thread's path adds its hand, the queue and the buffer actor: 3 cycles more."""
    direct = capture_queue_frame_ages([t_r] * 300, n_buffers=n_buffers, camera_thread=False)[20:]
    k = n_buffers - 1
    assert np.all(direct <= k * t_r + 1e-9) and np.all(direct >= k * t_r - PERIOD - 1e-9)
    actors = capture_queue_frame_ages([t_r] * 300, n_buffers=n_buffers)[20:]
    assert actors.mean() - direct.mean() == pytest.approx(3 * t_r, abs=PERIOD)


def test_a_direct_reader_faster_than_the_camera_waits_for_each_frame() -> None:
    ages = capture_queue_frame_ages([0.01] * 300, camera_thread=False)
    assert ages.max() <= 1e-9  # read() blocks until the next frame and returns as it lands


def test_fewer_driver_buffers_mean_younger_frames() -> None:
    four = capture_queue_frame_ages([0.1] * 200)[20:].mean()
    two = capture_queue_frame_ages([0.1] * 200, n_buffers=2)[20:].mean()
    assert two == pytest.approx(four - 2 * 0.1, abs=PERIOD)  # two buffers fewer: two cycles younger


def test_the_age_follows_each_cycles_time() -> None:
    rng = np.random.default_rng(0)
    t_r = rng.uniform(0.06, 0.14, 400)
    ages = capture_queue_frame_ages(t_r)
    assert len(ages) == len(t_r)
    # the frame a cycle starts on was taken just after a read 6 cycles earlier: the sum of those 6 cycles' times
    window = np.array([t_r[i - 6 : i].sum() for i in range(26, 400)])
    assert np.all(ages[26:] <= window + 1e-9) and np.all(ages[26:] > window - PERIOD)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError):
        capture_queue_frame_ages([0.1], n_buffers=1)
    with pytest.raises(ValueError):
        capture_queue_frame_ages([0.1], period_s=0.0)


def _world(**world: object):
    from deepnncar.paths import tracks_dir
    from deepnncar.sim.params import SimParams
    from deepnncar.sim.track import load_track
    from deepnncar.sim.world import World

    return World(load_track(tracks_dir() / "track1.yaml"), SimParams.model_validate({"world": world}), seed=0)


def test_the_world_charges_the_queue_per_render_call() -> None:
    """frame_age_model capture_queue: each frame handed out is as old as the queue makes it at that call, plus the
    exposure and transfer; called once per 0.105 s cycle, about 6 cycles on the actors' path and 4 on the direct
    path with 5 buffers (the fifth pass's default); called at the camera's rate, fresh."""
    actors = {"capture_path": "actors", "capture_buffers": 4}
    slow = _world(frame_age_model="capture_queue", capture_base_s=0.05, **actors)
    ages = []
    for _ in range(40):
        ages.append(slow.next_frame_age_s())
        slow.step(0.105)
    assert all(0.05 + 0.63 - PERIOD - 1e-6 < a <= 0.05 + 0.63 + 1e-6 for a in ages[10:])
    direct = _world(frame_age_model="capture_queue", capture_base_s=0.05)
    assert (direct.params.world.capture_path, direct.params.world.capture_buffers) == ("direct", 5)
    ages = []
    for _ in range(40):
        ages.append(direct.next_frame_age_s())
        direct.step(0.105)
    assert all(0.05 + 0.42 - PERIOD - 1e-6 < a <= 0.05 + 0.42 + 1e-6 for a in ages[10:])
    fast = _world(frame_age_model="capture_queue", capture_base_s=0.05, **actors)
    ages = []
    for _ in range(60):
        ages.append(fast.next_frame_age_s())
        fast.step(PERIOD)
    assert max(ages[10:]) <= 0.05 + 2 * PERIOD + 1e-6  # the collection loop's pace: at most two frames queued
    assert _world(frame_age_model="constant").next_frame_age_s() == 0.30  # the constant model: frame_age_s


def test_the_rendered_pose_is_that_old() -> None:
    w = _world(frame_age_model="capture_queue", capture_base_s=0.0)
    w.apply_pwm(15.0, 15.65)
    for _ in range(30):
        w.step(0.1)
        age = w.next_frame_age_s()
        pose = w.camera_pose(age)
    assert (w.time_us - pose.time_us) / 1e6 == pytest.approx(age, abs=0.006)  # one physics sub-step


@pytest.fixture
def rendered_ages(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    """The age of every frame the world renders (World.camera_pose's argument)."""
    from deepnncar.sim.world import World

    ages: list[float] = []
    pose = World.camera_pose

    def spy(self: World, age_s: float | None = None):  # type: ignore[no-untyped-def]
        ages.append(self.params.world.frame_age_s if age_s is None else age_s)
        return pose(self, age_s)

    monkeypatch.setattr(World, "camera_pose", spy)
    return ages


def test_the_default_world_collects_on_fresh_frames(rendered_ages: list[float], tmp_path) -> None:
    """`deepnncar collect` (30 Hz, a loop reading the camera itself, as the authors' data-collection mode did) gets
    frames as old as the exposure and transfer only, not the queue's ~0.5 s."""
    from deepnncar.cli import main
    from deepnncar.config import load_config

    assert load_config().sim.world.frame_age_model == "capture_queue"  # the default world
    argv = ["collect", "--hal", "sim", "--driver", "human", "--track", "track1", "--frames", "60", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "d")]) == 0
    assert len(rendered_ages) == 60
    assert rendered_ages == pytest.approx([0.05] * 60)


@pytest.mark.parametrize(
    ("path", "strategy", "low", "high", "floor"),
    [
        (None, "cv", 0.3, 0.42, 0.2),  # the default world (fifth pass): direct, 5 buffers
        (None, "fw", 0.45, 0.62, 0.3),
        ("actors", "cv", 0.45, 0.65, 0.3),  # the fourth pass's path, 4 buffers
        ("actors", "fw", 0.65, 0.9, 0.3),
    ],
)
def test_the_lockstep_drives_on_the_camera_paths_frames(
    rendered_ages: list[float], path: str | None, strategy: str, low: float, high: float, floor: float
) -> None:
    """The lockstep (eval, explore, report) renders once per cycle: each frame is as old as the camera path makes it
    for the strategy's measured T_R (docs/simulator.md "Fifth pass": ~0.36 s for cv and ~0.54 s for fw on the
    default direct path, ~0.52 and ~0.79 s on the actors' path), and a cycle starts as the last one ends."""
    from deepnncar.build import build_cycle, build_world
    from deepnncar.config import load_config
    from deepnncar.lab.lockstep import build_lockstep

    keys = {} if path is None else {"sim.world.capture_path": path, "sim.world.capture_buffers": 4}
    cfg = load_config(overrides={"run.strategy": strategy, "run.speed_mps": 0.35, **keys})
    world = build_world(cfg)
    build_lockstep(cfg, world, build_cycle(cfg)).run(None, 8.0, keep_records=False)
    steady = np.array(rendered_ages[20:])
    assert len(steady) > 30
    assert low < float(np.median(steady)) < high
    assert steady.min() > floor  # never a fresh frame while driving


def test_the_real_time_world_ages_its_camera_rate_frames_by_the_strategys_cycles() -> None:
    """`up --hal sim`: the world actor renders at 30 Hz; CameraRateFrameAges gives each frame the age of the cycle
    the pipeline is in, cycles drawn from the strategy's T_R (cv: ~0.37 s on the default direct path, ~0.54 s on
    the actors' path); the constant model: frame_age_s."""
    from deepnncar.config import load_config
    from deepnncar.sim.latency import sampler_from
    from deepnncar.sim.world import CameraRateFrameAges

    cfg = load_config(overrides={"run.strategy": "cv"})
    actors = {"capture_path": "actors", "capture_buffers": 4}
    for keys, low, high in (
        ({"frame_age_model": "capture_queue"}, 0.3, 0.45),
        ({"frame_age_model": "capture_queue", **actors}, 0.45, 0.65),
        ({"frame_age_model": "constant"}, 0.3 - 1e-9, 0.3 + 1e-9),
    ):
        world = _world(**keys)
        ages = CameraRateFrameAges(world, sampler_from(cfg.lockstep, "cv", 0))
        seen = []
        for _ in range(300):
            seen.append(ages.age_s())
            world.step(PERIOD)
        assert low < float(np.median(seen[60:])) < high
