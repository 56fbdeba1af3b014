"""Write the HIT-UAV *train* images that ``tools/train_detector.py`` holds out for model selection, as annotations.

    python tools/hituav_holdout.py --data ../shared/data/hit-uav --out holdout.json [--seed 20231213] [--n 150]

The trainer's own draw (it imports ``holdout_names``: ``numpy.random.default_rng(seed).choice`` over the sorted
train file names, without replacement), so ``mission-analyzer evaluate-detector --images DATA/images/train
--annotations holdout.json`` scores a pipeline on real frames the shipped model never trained on (its seed is in
the model's ONNX metadata and MODEL_CARD.md) without touching HIT-UAV val, which stays for reporting. The file keeps
HIT-UAV's own layout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

DEFAULT_SEED = 20231213  # tools/train_detector.py --seed default; the shipped model's metadata "seed"
DEFAULT_N = 150  # tools/train_detector.py --holdout default


def holdout_names(file_names: list[str], seed: int, n: int) -> set[str]:
    """The trainer's held-out draw: ``n`` of the sorted names, chosen by ``default_rng(seed)``."""
    return set(np.random.default_rng(seed).choice(sorted(file_names), n, replace=False).tolist())


def holdout_annotations(train: dict, seed: int, n: int) -> dict:
    """``train`` (HIT-UAV JSON: ``images`` with ``filename``, ``annotation``) cut to the held-out images."""
    keep = holdout_names([im["filename"] for im in train["images"]], seed, n)
    images = [im for im in train["images"] if im["filename"] in keep]
    ids = {im["id"] for im in images}
    annotations = [a for a in train["annotation"] if a["image_id"] in ids]
    return {**train, "images": images, "annotation": annotations}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="HIT-UAV root (annotations/train.json)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--n", type=int, default=DEFAULT_N)
    args = ap.parse_args(argv)
    train = json.loads((args.data / "annotations" / "train.json").read_text())
    subset = holdout_annotations(train, args.seed, args.n)
    args.out.write_text(json.dumps(subset) + "\n")
    print(f"{args.out}: {len(subset['images'])} images, {len(subset['annotation'])} boxes", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
