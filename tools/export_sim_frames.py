"""Training frames from the calibrated simulator: domain-randomised sorties -> JPEG frames + COCO person boxes.

    python tools/export_sim_frames.py --out /root/sim-frames --sorties 40 --seed-base 50000 [--every-s 1.0] \
        [--daylight day] [--surround-texture-gain 1]

Each sortie is ``analyzer.simulate.randomize.domain_randomized(seed)`` (altitude 30-120 m, pitch -45..-90, HFOV
30-60, measured texture and person contrast, warm clutter, AGC jumps, blur, NUC drift, noise), rendered for
``--duration`` seconds; every ``--every-s`` seconds one frame is decoded from the sortie's video (the codec's
artefacts included, as the pipeline sees it) and written as ``images/sim/<sortie>_<frame>.jpg`` (quality 95,
like HIT-UAV's JPEGs). ``annotations/sim.json`` (HIT-UAV/COCO layout, category 0 = Person) holds the persons'
truth boxes of those frames whose visible fraction is at least ``--min-visibility``; less visible persons become
ignore regions (category "DontCare"), so the loss neither rewards nor punishes them. Animals, rocks and crowns are
not annotated: they are the background a person detector must learn to reject. The animals' and warm rocks' boxes
(``truth/clutter_gt.txt``, at least ``--min-visibility`` visible) go to ``annotations/sim-hard-negatives.json``
(``{file name: [[x0, y0, x1, y1], ...]}``): ``train_detector.py --hard-negative-weight K`` punishes a person
score there K times as hard as on plain background. Rerunning on an existing ``--out`` reuses its sorties.

``--surround-texture-gain 1`` gives measured ground HIT-UAV's variability around persons (local SNR as in real
frames, docs/simulator.md; since 2026-12-22, session 13); the default 0 renders the frames the shipped model was
trained on.

Seeds: the generalization benchmark uses 1000+ (fit) and 2000+ (test); keep ``--seed-base`` away from both so no
benchmark scene is ever trained on. The layout is a HIT-UAV root, so ``train_detector.py --extra ROOT:sim`` reads it.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import cv2
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

log = logging.getLogger("export_sim_frames")

PERSON_CLASS = 1  # gt.txt class of a person (mission.json "mot_classes")
CLUTTER_CLASSES = (2, 3)  # clutter_gt.txt: animal, warm rock
DONTCARE_CATEGORY = 4


def export_sortie(mission: Path, name: str, out: Path, every_s: float, min_visibility: float,
                  images: list, annotations: list, hard_negatives: dict) -> None:
    manifest = json.loads((mission / "mission.json").read_text())
    fps = float(manifest["fps"])
    gt = pd.read_csv(mission / "truth" / "gt.txt", header=None,
                     names=["frame", "id", "x", "y", "w", "h", "conf", "cls", "vis"])
    gt = gt[gt["cls"] == PERSON_CLASS]
    clutter = pd.read_csv(mission / "truth" / "clutter_gt.txt", header=None,
                          names=["frame", "id", "x", "y", "w", "h", "conf", "cls", "vis"])
    clutter = clutter[clutter["cls"].isin(CLUTTER_CLASSES) & (clutter["vis"] >= min_visibility)]
    step = max(1, round(every_s * fps))
    cap = cv2.VideoCapture(str(mission / "sortie.mp4"))
    frame = 0
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frame += 1  # MOT frames count from 1
        if (frame - 1) % step:
            continue
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        file_name = f"{name}_{frame:05d}.jpg"
        cv2.imwrite(str(out / "images" / "sim" / file_name), gray, [cv2.IMWRITE_JPEG_QUALITY, 95])
        image_id = len(images)
        images.append({"id": image_id, "filename": file_name, "width": gray.shape[1], "height": gray.shape[0]})
        for row in gt[gt["frame"] == frame].itertuples():
            category = 0 if row.vis >= min_visibility else DONTCARE_CATEGORY
            annotations.append({"id": len(annotations), "image_id": image_id, "category_id": category,
                                "bbox": [float(row.x), float(row.y), float(row.w), float(row.h)],
                                "area": float(row.w * row.h)})
        hard = clutter[clutter["frame"] == frame]
        hard_negatives[file_name] = [[float(r.x), float(r.y), float(r.x + r.w), float(r.y + r.h)]
                                     for r in hard.itertuples()]
    cap.release()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--sorties", type=int, default=40)
    ap.add_argument("--seed-base", type=int, default=50000)
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--every-s", type=float, default=1.0)
    ap.add_argument("--min-visibility", type=float, default=0.4)
    ap.add_argument("--daylight", choices=("all", "day", "night"), default="all",
                    help="HIT-UAV frames the persons' contrast and the ground texture are drawn from (day: fainter)")
    ap.add_argument("--surround-texture-gain", type=float, default=0.0,
                    help="measured ground's variability around persons, x HIT-UAV's (0: the shipped model's frames)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("analyzer").setLevel(logging.ERROR)
    if args.seed_base < 3000 and args.seed_base + args.sorties > 1000:
        raise SystemExit("--seed-base overlaps the generalization benchmark's seeds (1000+ fit, 2000+ test)")
    from analyzer.errors import ConfigError
    from analyzer.simulate import simulate_mission
    from analyzer.simulate.randomize import domain_randomized

    (args.out / "images" / "sim").mkdir(parents=True, exist_ok=True)
    (args.out / "annotations").mkdir(exist_ok=True)
    images: list = []
    annotations: list = []
    hard_negatives: dict = {}
    work = args.out / "missions"
    for k in range(args.sorties):
        seed = args.seed_base + k
        params = domain_randomized(seed).replace(
            duration_s=args.duration, daylight=args.daylight, surround_texture_gain=args.surround_texture_gain
        )
        mission = work / f"s{seed}"
        if not (mission / "mission.json").is_file():
            try:
                simulate_mission(mission, params, force=True)
            except ConfigError as err:  # a randomised scene that cannot hold its persons: skip the seed
                log.warning("sortie %d (seed %d) skipped: %s", k, seed, err)
                continue
        before = len(images)
        export_sortie(mission, f"s{seed}", args.out, args.every_s, args.min_visibility, images, annotations,
                      hard_negatives)
        log.info("sortie %d (seed %d, %.0f m, hfov %.0f): %d frames", k, seed, params.altitude_m, params.hfov_deg,
                 len(images) - before)
    doc = {"images": images, "annotation": annotations,
           "categories": [{"id": 0, "name": "Person"}, {"id": DONTCARE_CATEGORY, "name": "DontCare"}],
           "info": {"description": "mission-analyzer simulator, domain_randomized", "seed_base": args.seed_base,
                    "daylight": args.daylight, "surround_texture_gain": args.surround_texture_gain}}
    (args.out / "annotations" / "sim.json").write_text(json.dumps(doc))
    (args.out / "annotations" / "sim-hard-negatives.json").write_text(json.dumps(hard_negatives))
    n_persons = sum(a["category_id"] == 0 for a in annotations)
    n_hard = sum(len(v) for v in hard_negatives.values())
    log.info("%d frames, %d person boxes, %d animal/rock boxes -> %s", len(images), n_persons, n_hard, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
