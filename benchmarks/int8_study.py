"""Static int8 quantization of the shipped detector: how much faster, and what it costs on HIT-UAV val.

    python benchmarks/int8_study.py --data /work/shared/data/hit-uav --out /tmp/int8 [--calibration 64]

Quantizes ``analyzer/data/models/sar-centernet.onnx`` with ``onnxruntime.quantization.quantize_static``
(per-channel int8 weights, uint8 activations, QDQ and QOperator formats) calibrated on ``--calibration`` HIT-UAV
train frames (seeded pick), times the bare model on one 640x512 frame (2 threads, after a warm-up) beside the
float model in the same process, and prints the commands that evaluate each on HIT-UAV val
(``tools/eval_detector.py``). Measured 2026-12-18 (2-core AMD EPYC, AVX2, no VNNI): float 20.3 ms, QDQ 15.6 ms,
QOperator 14.6 ms (1.39x); Person AP50 on val 0.665 -> 0.403 (QOperator): not shipped.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

MODEL = Path(__file__).resolve().parents[1] / "analyzer" / "data" / "models" / "sar-centernet.onnx"


def calibration_frames(data: Path, n: int, seed: int = 0) -> list[np.ndarray]:
    images = sorted((data / "images" / "train").glob("*.jpg"))
    pick = np.random.default_rng(seed).choice(len(images), min(n, len(images)), replace=False)
    frames = []
    for i in pick:
        gray = cv2.imread(str(images[i]), cv2.IMREAD_GRAYSCALE).astype(np.float32)
        canvas = np.full((512, 640), 114.0, np.float32)
        canvas[: min(512, gray.shape[0]), : min(640, gray.shape[1])] = gray[:512, :640]
        frames.append(canvas[None, None])
    return frames


def time_model(path: Path, repeat: int = 40) -> float:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = 2, 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(1).uniform(0, 255, (1, 1, 512, 640)).astype(np.float32)
    for _ in range(5):
        session.run(None, {"image8": x})
    t0 = time.perf_counter()
    for _ in range(repeat):
        session.run(None, {"image8": x})
    return (time.perf_counter() - t0) / repeat * 1000


def main() -> None:
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--calibration", type=int, default=64)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    frames = calibration_frames(args.data, args.calibration)

    class Frames(CalibrationDataReader):
        def __init__(self) -> None:
            self.it = iter(frames)

        def get_next(self) -> dict[str, np.ndarray] | None:
            x = next(self.it, None)
            return None if x is None else {"image8": x}

    pre = args.out / "pre.onnx"
    quant_pre_process(str(MODEL), str(pre), skip_symbolic_shape=True)
    models = {"float": MODEL}
    for fmt, name in ((QuantFormat.QDQ, "int8-qdq.onnx"), (QuantFormat.QOperator, "int8-qop.onnx")):
        quantize_static(str(pre), str(args.out / name), Frames(), quant_format=fmt, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)  # fmt: skip
        models[name] = args.out / name
    base = None
    for label, path in models.items():
        ms = time_model(path)
        base = base or ms
        print(f"{label:14} {ms:6.1f} ms  {base / ms:4.2f}x")
    for label, path in models.items():
        print(f"python tools/eval_detector.py --data {args.data} --model {path} --out {args.out / (label + '.json')}")


if __name__ == "__main__":
    main()
