"""Crash-safe files (issue 8, part 5): Q-tables, LEC models, calibrate's configs, the forecaster and run reports are
written to a temp file in the same folder, fsynced, then renamed over the target. A crash before the rename (here:
os.replace raising) leaves the old file byte-for-byte intact. The dataset recorder's kill -9 test lives in
tests/test_lec_dataset.py (test_sigkill_mid_run_loses_no_acknowledged_record)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from deepnncar.commands.common import write_json_atomic
from deepnncar.rl.qtable import QTable, load_qtable, save_qtable


class Crash(Exception):
    pass


def record_atomic_write(monkeypatch: pytest.MonkeyPatch, crash: bool) -> list[tuple[str, object]]:
    """Log fsync and replace calls (in order); with crash=True, replace raises as if the power went."""
    calls: list[tuple[str, object]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        calls.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(src: object, dst: object) -> None:
        calls.append(("replace", (str(src), str(dst))))
        if crash:
            raise Crash
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return calls


def _qtable(path: Path, version: int) -> None:
    table = QTable.zeros()
    table.q[...] = float(version)
    save_qtable(path, table)


def _forecaster(path: Path, version: int) -> None:
    from deepnncar.resources.forecaster import Forecaster, ForecasterMeta

    meta = ForecasterMeta(features=("temperature_c",), x_mean=np.zeros(1), x_std=np.ones(1), y_mean=float(version),
                          y_std=1.0, horizon_s=30.0, sample_period_s=30.0)  # fmt: skip
    layers = [(np.full((1, 2), float(version)), np.zeros(2)), (np.ones((2, 1)), np.zeros(1))]
    Forecaster(meta, layers).save(path.with_suffix(""))


def _calibrated_config(path: Path, version: int) -> None:
    from deepnncar.calibration import write_config

    write_config(path, {"hal": "car", "run": {"seed": version}})


def _report(path: Path, version: int) -> None:
    write_json_atomic(path, {"version": version})


WRITERS: dict[str, tuple[str, Callable[[Path, int], None]]] = {
    "qtable": ("q.npz", _qtable),
    "forecaster": ("forecaster.npz", _forecaster),
    "calibrate config": ("car.yaml", _calibrated_config),
    "run report": ("r.json", _report),
}


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_write_is_temp_fsync_rename_and_a_crash_keeps_the_old_file(
    kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    name, write = WRITERS[kind]
    target = tmp_path / name
    write(target, 1)
    old = target.read_bytes()
    with monkeypatch.context() as m:
        calls = record_atomic_write(m, crash=False)
        write(target, 2)
    replaces = [c[1] for c in calls if c[0] == "replace" and str(c[1][1]) == str(target)]  # type: ignore[index]
    assert len(replaces) == 1, calls
    src, _dst = replaces[0]  # type: ignore[misc]
    assert Path(src).parent == tmp_path, "the temp file must be in the target's folder (rename is atomic there)"
    fsynced = [c[1] for c in calls[: calls.index(("replace", replaces[0]))] if c[0] == "fsync"]
    assert src in fsynced, "the temp file must be fsynced before the rename"
    assert target.read_bytes() != old
    new = target.read_bytes()
    with monkeypatch.context() as m:
        record_atomic_write(m, crash=True)
        with pytest.raises(Crash):
            write(target, 3)
    assert target.read_bytes() == new, "a crash before the rename changed the file"
    leftovers = [p for p in tmp_path.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp")]
    assert len(leftovers) <= 1  # at most the crashed temp file (a real crash leaves it too), never a half target


def test_crashed_qtable_write_leaves_a_loadable_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "q.npz"
    _qtable(target, 1)
    with monkeypatch.context() as m:
        record_atomic_write(m, crash=True)
        with pytest.raises(Crash):
            _qtable(target, 2)
    assert float(load_qtable(target).q.max()) == 1.0


def test_lec_model_export_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("torch")
    from deepnncar.lec.model import DaveIISpeed
    from deepnncar.lec.train import export_onnx

    target = tmp_path / "lec.onnx"
    target.write_bytes(b"old model")
    with monkeypatch.context() as m:
        calls = record_atomic_write(m, crash=True)
        with pytest.raises(Crash):
            export_onnx(DaveIISpeed(), target)
    assert target.read_bytes() == b"old model"
    (src, dst) = next(c[1] for c in calls if c[0] == "replace")  # type: ignore[misc]
    assert Path(dst) == target and Path(src).parent == tmp_path
    assert ("fsync", src) in calls
