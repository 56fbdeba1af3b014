"""Frames recorded black-hot or in a colour palette: what the pipeline finds with and without ``[source] palette``.

A check of the input path, not a fit: nothing is chosen here (palette decoding has no tuned parameter). Two
materials, each written in every palette from its white-hot frames:

* rendered sorties of the generalization benchmark (``--missions OUT/missions/fit`` of
  ``benchmarks/generalization.py``; ``--sorties`` names them): each video decoded, coloured and re-encoded
  (mp4v, as the simulator writes), then run with ``--pipeline`` (default ``sar-default``) reading the frames
  as they are and with the palette named; a gray re-encode is the reference (the same second compression);
* HIT-UAV val (``--hituav ROOT``): the real frames written as PNG in each palette, ``evaluate-detector`` with
  ``--detector-pipeline`` (default ``sar-learned``) with and without the palette.

    .venv/bin/python benchmarks/palette_study.py --out OUT --missions GEN/missions/fit \\
        --hituav ../shared/data/hit-uav

Writes ``OUT/sorties.csv``, ``OUT/hituav.csv`` and ``OUT/summary.md``. About 40 s per sortie and run on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
from generalization import MIN_VISIBLE_S, score_sortie  # noqa: E402

SORTIES = ("a50-oblique-textured-sparse", "a70-nadir-meadow-sparse", "a50-oblique-meadow-sparse",
           "a70-nadir-textured-sparse")  # fmt: skip
PALETTES = ("black-hot", "jet", "inferno", "hot")


def paint(gray: np.ndarray, palette: str) -> np.ndarray:
    """White-hot 8-bit levels as a camera would record them in ``palette`` (BGR)."""
    if palette == "white-hot":
        return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    if palette == "black-hot":
        return cv2.cvtColor(255 - gray, cv2.COLOR_GRAY2BGR)
    return cv2.applyColorMap(gray, getattr(cv2, f"COLORMAP_{palette.upper()}"))


def write_sortie(src: Path, dst: Path, palette: str) -> Path:
    """``src``'s sortie with its video re-encoded in ``palette`` (logs and truth copied)."""
    if (dst / "sortie.mp4").is_file():
        return dst
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("mission.json", "sortie.SRT"):
        shutil.copy(src / name, dst / name)
    shutil.copytree(src / "truth", dst / "truth", dirs_exist_ok=True)
    cap = cv2.VideoCapture(str(src / "sortie.mp4"))
    size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    out = cv2.VideoWriter(str(dst / "sortie.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), cap.get(cv2.CAP_PROP_FPS), size)
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        out.write(paint(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), palette))
    out.release()
    return dst


def pipeline_reading(out: Path, base: str, palette: str) -> str:
    """A pipeline file: ``base`` with ``[source] palette``."""
    from analyzer.config import load_pipeline

    fps = load_pipeline(base).params("pipeline").analysis_fps
    path = out / "pipelines" / f"{Path(base).stem}-{palette}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        f'[pipeline]\nbase = "{base}"\nname = "{Path(base).stem}-{palette}"\nanalysis_fps = {fps}\n\n'
        f'[source]\npalette = "{palette}"\n'
    )
    return str(path)


def sortie_rows(args: argparse.Namespace) -> pd.DataFrame:
    rows = []
    for name in args.sorties:
        for palette in ("white-hot", *args.palettes):
            mission = write_sortie(args.missions / name, args.out / "missions" / palette / name, palette)
            readers = [("as is", args.pipeline)]
            if palette != "white-hot":
                readers.append(("palette named", pipeline_reading(args.out, args.pipeline, palette)))
            for read_as, pipeline in readers:
                run_dir = args.out / "runs" / palette / read_as.replace(" ", "-") / name
                r = score_sortie(mission, pipeline, run_dir, MIN_VISIBLE_S)
                rows.append({"sortie": name, "recorded": palette, "read": read_as, "found": r["persons_found"],
                             "eligible": r["persons_eligible"], "false": r["false_candidates"],
                             "flight_min": r["flight_minutes"]})  # fmt: skip
                print(rows[-1], flush=True)
    return pd.DataFrame(rows)


def hituav_rows(args: argparse.Namespace) -> pd.DataFrame:
    from analyzer.config import load_pipeline
    from analyzer.detect.registry import build_detector
    from analyzer.evaluation.detector_eval import evaluate_detector

    images = args.hituav / "images" / "val"
    annotations = args.hituav / "annotations" / "val.json"
    detector = build_detector(load_pipeline(args.detector_pipeline).params("detect"))
    renamed = args.out / "hituav" / "val-png.json"
    renamed.parent.mkdir(parents=True, exist_ok=True)
    renamed.write_text(json.dumps(json.loads(annotations.read_text())).replace('.jpg"', '.png"'))
    white = evaluate_detector(detector, images, annotations)["per_class"]["Person"]["ap50"]
    rows = [{"recorded": "white-hot", "read": "as is", "person_ap50": white}]
    for palette in args.palettes:
        folder = args.out / "hituav" / palette
        folder.mkdir(exist_ok=True)
        for src in sorted(images.glob("*.jpg")):
            if not (folder / f"{src.stem}.png").is_file():
                cv2.imwrite(str(folder / f"{src.stem}.png"), paint(cv2.imread(str(src), cv2.IMREAD_GRAYSCALE), palette))
        for read_as, named in (("as is", "white-hot"), ("palette named", palette)):
            ap = evaluate_detector(detector, folder, renamed, palette=named)["per_class"]["Person"]["ap50"]
            rows.append({"recorded": palette, "read": read_as, "person_ap50": ap})
            print(rows[-1], flush=True)
    return pd.DataFrame(rows)


def summary(sorties: pd.DataFrame | None, hituav: pd.DataFrame | None) -> str:
    lines = []
    if sorties is not None:
        g = sorties.groupby(["recorded", "read"], sort=False)[["found", "eligible", "false", "flight_min"]].sum()
        lines += ["| recorded | read | persons found | false candidates (per flight minute) |", "|---|---|---|---|"]
        for (rec, read), r in g.iterrows():
            found, eligible, false = int(r.found), int(r.eligible), int(r.false)
            lines.append(f"| {rec} | {read} | {found}/{eligible} | {false} ({false / r.flight_min:.1f}) |")
        lines.append("")
    if hituav is not None:
        lines += ["| recorded | read | HIT-UAV val Person AP50 |", "|---|---|---|"]
        lines += [f"| {r.recorded} | {r.read} | {r.person_ap50:.3f} |" for r in hituav.itertuples()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--missions", type=Path, default=None, help="rendered sorties (generalization OUT/missions/fit)")
    ap.add_argument("--sorties", nargs="+", default=list(SORTIES))
    ap.add_argument("--pipeline", default="sar-default", help="the pipeline run on the sorties")
    ap.add_argument("--hituav", type=Path, default=None, help="HIT-UAV root (images/val, annotations/val.json)")
    ap.add_argument("--detector-pipeline", default="sar-learned", help="the detector evaluated on HIT-UAV val")
    ap.add_argument("--palettes", nargs="+", default=list(PALETTES))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    sorties = hituav = None
    if args.missions is not None:
        sorties = sortie_rows(args)
        sorties.to_csv(args.out / "sorties.csv", index=False)
    if args.hituav is not None:
        hituav = hituav_rows(args)
        hituav.to_csv(args.out / "hituav.csv", index=False)
    text = summary(sorties, hituav)
    (args.out / "summary.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
