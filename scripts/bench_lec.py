"""LEC inference latency, single thread: onnxruntime vs cv2.dnn vs torch. Prints p50/p99 in ms.

    PYTHONPATH=. .venv/bin/python scripts/bench_lec.py [--model models/lec.onnx] [--n 300]

Times LecModel.predict (preprocess + network + unscale) on a 320x240 BGR frame. Without --model (or if the file is
missing) a random-weight model is exported to a temp dir first (needs torch); weights do not change the cost.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from deepnncar.paths import models_dir


def _percentiles(fn: Callable[[], object], n: int, warmup: int = 20) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    return float(np.percentile(times, 50)), float(np.percentile(times, 99))


def _random_model(directory: Path) -> Path:
    import json

    from deepnncar.lec.model import DaveIISpeed, layer_table
    from deepnncar.lec.train import build_metadata, export_onnx

    model = DaveIISpeed().train(False)
    path = directory / "bench.onnx"
    export_onnx(model, path)
    path.with_suffix(".json").write_text(json.dumps(build_metadata(*layer_table(model))))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=models_dir() / "lec.onnx")
    ap.add_argument("--n", type=int, default=300)
    args = ap.parse_args()

    from deepnncar.lec.inference import LecModel
    from deepnncar.lec.preprocess import preprocess, speed_feature

    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.model if args.model.is_file() else _random_model(Path(tmp))
        print(f"model: {path}  (n={args.n}, one thread each, LecModel.predict on a 320x240 frame)")
        for backend in ("onnxruntime", "opencv"):
            model = LecModel.load(path, backend=backend)
            p50, p99 = _percentiles(lambda m=model: m.predict(frame, 15.64), args.n)
            print(f"{backend:12s} p50 {p50:6.2f} ms  p99 {p99:6.2f} ms")
        p50, p99 = _percentiles(lambda: preprocess(frame), args.n)
        print(f"{'preprocess':12s} p50 {p50:6.2f} ms  p99 {p99:6.2f} ms  (included above)")
        try:
            import torch
        except ImportError:
            print("torch        not installed (train extra); skipped")
            return
        from deepnncar.lec.model import DaveIISpeed

        torch.set_num_threads(1)
        net = DaveIISpeed().train(False)
        speed = torch.tensor([[speed_feature(15.64)]], dtype=torch.float32)

        def run_torch() -> object:
            with torch.no_grad():
                return float(net(torch.from_numpy(preprocess(frame)), speed)[0, 0])

        p50, p99 = _percentiles(run_torch, args.n)
        print(f"{'torch':12s} p50 {p50:6.2f} ms  p99 {p99:6.2f} ms  (torch {torch.__version__})")


if __name__ == "__main__":
    main()
