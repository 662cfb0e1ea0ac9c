"""Bad inputs to every command (issue 8, part 3; the cases are listed in docs/bad-inputs.md).

Each case: one line on stderr naming the file (or key/flag) and the problem, exit code 2, no traceback, and nothing
already on disk is overwritten or corrupted (every file in the test's folder is hashed before and after). The cases
run in-process through `deepnncar.cli.main` (fast); one runs as a subprocess to check the real exit code.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from deepnncar import paths
from deepnncar.cli import main

SHIPPED_MODEL = paths.resolve_shipped("models/lec.onnx")
SHIPPED_QTABLE = paths.resolve_shipped("qtables/dw-track1.npz")


def snapshot(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*"))
        if p.is_file()
    }  # fmt: skip


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = main(args)
    except SystemExit as exc:  # argparse errors exit from inside parse_args
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


# --- fixtures that build bad files ------------------------------------------------------------------------------
def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def track_yaml(points: list[tuple[float, float]], tarp: tuple[float, float] = (3.05, 3.66)) -> str:
    pts = "\n".join(f"  - [{x:.3f}, {y:.3f}]" for x, y in points)
    head = f"name: bad\nlane_width: 0.70\nline_width: 0.05\ntarp: [{tarp[0]}, {tarp[1]}]\nstart: 0\n"
    return f"{head}centerline:\n{pts}\n"


def circle(cx: float, cy: float, r: float, n: int = 24) -> list[tuple[float, float]]:
    return [(cx + r * np.cos(2 * np.pi * k / n), cy + r * np.sin(2 * np.pi * k / n)) for k in range(n)]


def figure_eight(n: int = 48) -> list[tuple[float, float]]:
    return [(1.5 + 1.0 * np.sin(2 * np.pi * k / n), 1.8 + 1.2 * np.sin(4 * np.pi * k / n)) for k in range(n)]


def lec_copy(tmp: Path, mutate: Callable[[Path], None] | None = None, meta: bool = True) -> Path:
    model = tmp / "m" / "lec.onnx"
    model.parent.mkdir(exist_ok=True)
    shutil.copy(SHIPPED_MODEL, model)
    if meta:
        shutil.copy(SHIPPED_MODEL.with_suffix(".json"), model.with_suffix(".json"))
    if mutate is not None:
        mutate(model)
    return model


def truncate(path: Path, keep: float = 0.3) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def wrong_input_model(path: Path) -> None:
    """A valid ONNX graph whose input is called `x`, not the metadata's `image`/`speed`."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 66, 200])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, 66, 200])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "wrong", [x], [y])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))


def qtable_copy(tmp: Path, change: Callable[[dict[str, np.ndarray]], None] | None, trunc: bool = False) -> Path:
    out = tmp / "q.npz"
    if change is None:
        shutil.copy(SHIPPED_QTABLE, out)
    else:
        with np.load(SHIPPED_QTABLE, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        change(arrays)
        with open(out, "wb") as fh:
            np.savez(fh, **arrays)
    if trunc:
        truncate(out, 0.5)
    return out


def _wrong_shape(a: dict[str, np.ndarray]) -> None:
    a["q"] = a["q"][..., :1].copy()


def _wrong_grid(a: dict[str, np.ndarray]) -> None:
    grid = next(k for k in a if k not in ("q", "visits", "format_version") and a[k].dtype.kind == "f")
    a[grid] = a[grid] * 1.5 + 0.1


def dataset(tmp: Path, damage: str) -> Path:
    from deepnncar.lec.dataset import RECORDS, DatasetRecorder

    d = tmp / "data"
    rng = np.random.default_rng(8)
    with DatasetRecorder(d) as rec:
        for i in range(6):
            rec.write(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8), 15.0, 15.6, 0.5, 0.1 * i)
    if damage == "missing_image":
        sorted((d / "images").iterdir())[2].unlink()
    elif damage == "truncated_record":
        lines = (d / RECORDS).read_text().splitlines(keepends=True)
        lines[2] = lines[2][: len(lines[2]) // 2] + "\n"  # a cut record in the middle, not a torn tail
        (d / RECORDS).write_text("".join(lines))
    return d


# --- the cases -------------------------------------------------------------------------------------------------
# (id, builder(tmp) -> argv, text the one line must contain)
CASES: list[tuple[str, Callable[[Path], list[str]], str]] = [
    (
        "config unknown key",
        lambda t: ["eval", "--config", str(write(t / "c.yaml", "run:\n  speeed: 0.3\n")), "--out", str(t / "o")],
        "c.yaml: key run.speeed: unknown key",
    ),
    (
        "config wrong type",
        lambda t: ["eval", "--config", str(write(t / "c.yaml", "run:\n  speed_mps: fast\n")), "--out", str(t / "o")],
        "run.speed_mps",
    ),
    (
        "config out of range",
        lambda t: [
            "eval",
            "--config",
            str(write(t / "c.yaml", "actuation:\n  watchdog_s: 99\n")),
            "--out",
            str(t / "o"),
        ],
        "actuation.watchdog_s",
    ),
    (
        "config not YAML",
        lambda t: ["eval", "--config", str(write(t / "c.yaml", "run: [\n")), "--out", str(t / "o")],
        "c.yaml",
    ),
    ("config missing", lambda t: ["eval", "--config", str(t / "none.yaml"), "--out", str(t / "o")], "none.yaml"),
    ("--set wrong type", lambda t: ["eval", "--set", "run.seed=abc", "--out", str(t / "o")], "run.seed"),
    ("--set unknown key", lambda _t: ["up", "--set", "run.nonsense=1"], "nonsense"),
    (
        "track self-crossing",
        lambda t: ["eval", "--track", str(write(t / "t.yaml", track_yaml(figure_eight()))), "--out", str(t / "o")],
        "t.yaml",
    ),
    (
        "track off the tarp",
        lambda t: [
            "eval",
            "--track",
            str(write(t / "t.yaml", track_yaml(circle(2.5, 1.8, 1.2)))),
            "--out",
            str(t / "o"),
        ],
        "t.yaml",
    ),
    (
        "track too tight",
        lambda t: [
            "eval",
            "--track",
            str(write(t / "t.yaml", track_yaml(circle(1.5, 1.8, 0.25)))),
            "--out",
            str(t / "o"),
        ],
        "t.yaml",
    ),
    ("track missing", lambda t: ["eval", "--track", str(t / "none.yaml"), "--out", str(t / "o")], "none.yaml"),
    ("track on up", lambda t: ["up", "--track", str(write(t / "t.yaml", track_yaml(figure_eight())))], "t.yaml"),
    (
        "model truncated",
        lambda t: [
            "eval",
            "--strategy",
            "lec",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"lec.model={lec_copy(t, truncate)}",
        ],
        "lec.onnx",
    ),
    (
        "model wrong inputs",
        lambda t: [
            "eval",
            "--strategy",
            "lec",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"lec.model={lec_copy(t, wrong_input_model)}",
        ],
        "image",
    ),
    (
        "model metadata missing",
        lambda t: [
            "eval",
            "--strategy",
            "lec",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"lec.model={lec_copy(t, meta=False)}",
        ],
        "lec.json",
    ),
    (
        "model missing",
        lambda t: [
            "eval",
            "--strategy",
            "lec",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"lec.model={t / 'none.onnx'}",
        ],
        "none.onnx",
    ),
    (
        "Q-table wrong shape",
        lambda t: [
            "eval",
            "--strategy",
            "dw",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"rl.qtable={qtable_copy(t, _wrong_shape)}",
        ],
        "q.npz",
    ),
    (
        "Q-table wrong discretisation",
        lambda t: [
            "eval",
            "--strategy",
            "dw",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"rl.qtable={qtable_copy(t, _wrong_grid)}",
        ],
        "another discretisation",
    ),
    (
        "Q-table truncated",
        lambda t: [
            "eval",
            "--strategy",
            "dw",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"rl.qtable={qtable_copy(t, None, trunc=True)}",
        ],
        "q.npz",
    ),
    (
        "Q-table missing",
        lambda t: [
            "eval",
            "--strategy",
            "dw",
            "--laps",
            "1",
            "--out",
            str(t / "o"),
            "--set",
            f"rl.qtable={t / 'none.npz'}",
        ],
        "none.npz",
    ),
    (
        "Q-table on up",
        lambda t: ["up", "--strategy", "dw", "--set", f"rl.qtable={qtable_copy(t, _wrong_shape)}"],
        "q.npz",
    ),
    ("model on up", lambda t: ["up", "--strategy", "lec", "--set", f"lec.model={lec_copy(t, truncate)}"], "lec.onnx"),
    (
        "explore resume bad Q-table",
        lambda t: [
            "explore",
            "--runs",
            "1",
            "--steps",
            "5",
            "--out",
            str(t / "new.npz"),
            "--resume",
            str(qtable_copy(t, _wrong_shape)),
        ],
        "q.npz",
    ),
    (
        "dataset missing image",
        lambda t: ["train", "--data", str(dataset(t, "missing_image")), "--out", str(t / "model"), "--epochs", "1"],
        "000002.jpg: image file missing",
    ),
    (
        "dataset truncated record",
        lambda t: ["train", "--data", str(dataset(t, "truncated_record")), "--out", str(t / "model"), "--epochs", "1"],
        "records.jsonl:3: bad JSON",
    ),
    ("dataset missing", lambda t: ["train", "--data", str(t / "none"), "--out", str(t / "model")], "none"),
    ("output dir under a file", lambda t: ["eval", "--laps", "1", "--out", str(write(t / "f", "x") / "o")], "f/o"),
    ("report dir missing", lambda t: ["up", "--report", str(t / "no" / "r.json")], "r.json"),
    (
        "explore out exists",
        lambda t: ["explore", "--runs", "1", "--steps", "5", "--out", str(qtable_copy(t, None))],
        "q.npz",
    ),
]


@pytest.mark.parametrize(("builder", "needle"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_overwritten(
    builder: Callable[[Path], list[str]], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if "train" in builder.__code__.co_names or "dataset" in builder.__code__.co_names:
        pytest.importorskip("torch")
    argv = builder(tmp_path)
    (tmp_path / "o").mkdir(exist_ok=True)
    (tmp_path / "o" / "results.json").write_text('{"previous": "run"}\n')  # an earlier result must survive
    before = snapshot(tmp_path)
    code, err = run_cli(argv, capsys)
    # eval's progress bar (tqdm, "...%|...") may start before a lazily loaded model or Q-table is read
    lines = [ln for ln in err.splitlines() if ln.strip() and "%|" not in ln]
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert needle in lines[0], lines[0]
    assert snapshot(tmp_path) == before, "a bad input changed files on disk"


def test_bad_config_exits_2_as_a_process(tmp_path: Path) -> None:
    cfg = write(tmp_path / "c.yaml", "run:\n  speed_mps: [1, 2]\n")
    result = subprocess.run(
        [sys.executable, "-m", "deepnncar.cli", "eval", "--config", str(cfg), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "c.yaml" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "o").exists()
