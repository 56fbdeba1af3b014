"""Fit the track-level object classifier (animal vs person) from simulated sorties; write its JSON model file.

    python tools/fit_object_classifier.py --work /tmp/classify-fit --hituav ../shared/data/hit-uav \
        --report docs/measurements/classify-fit.json          # seeds 100-131, 60 s each (~1 min per seed)

For each seed: a 60 s sortie with mixed clutter (the seed also draws the numbers of persons, walkers, animals,
rocks and crowns, the altitude and the gimbal pitch range) is simulated and analysed with ``sar-default`` and the
classifier off; every ever-confirmed track gets its feature record (``analyzer.classify.track_table``) and a truth
label from the simulator: the object (person in gt.txt, animal/rock in clutter_gt.txt) its matched boxes overlap
at IoU >= 0.2 in most frames, else "other". Runs and labels are kept in ``--work`` (features are recomputed).

Per non-person label (``NON_PERSON``: "animal"), an L2-regularised logistic regression of label-vs-person on the
standardised ``MODEL_FEATURES`` plus squared size terms, fitted by Newton's method on tracks seen >= 2 s.
Leave-one-seed-out cross-validation gives every track a held-out probability pooled over its re-identified
individual (as the stage decides); the shipped threshold is ``--margin`` log-odds above the largest held-out
probability of a person (an individual that is mostly a person, or a classified person track in any group), so no
held-out person is demoted. The report gives, held out, persons kept and animals and rocks demoted, as tracks and as
individuals; with ``--hituav``, the decision on real persons' box shapes (HIT-UAV val, annotated and as detected).
The final model is refitted on all seeds and written to analyzer/data/classify/object-classifier.json.

Left out after measurement: thermal contrast and view depression as features (with them a lying person of
moderate contrast in the independently rendered sortie of tests/test_independent_sortie.py scored P(animal) 0.96),
and a "rock" model (it demoted that sortie's lying persons as rocks at P 0.996).

Seeds must stay disjoint from the demo (7), seed 11 and the test seeds (``RESERVED_SEEDS``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analyzer.boxes import box_iou
from analyzer.classify import decide, detector_pad_px, track_table
from analyzer.classify.features import FEATURES
from analyzer.classify.model import MODEL_PATH, LogisticModel, save_models
from analyzer.evaluation.sortie import read_mot_truth

log = logging.getLogger("fit_object_classifier")

RESERVED_SEEDS = frozenset(range(0, 14))  # the demo (7), seed 11 and the seeds the tests simulate (0-6, 9, 12, 13)
LABEL_IOU = 0.2
PERSON, ANIMAL, ROCK, OTHER = "person", "animal", "rock", "other"
NON_PERSON = (ANIMAL,)  # one model per label, fitted against persons (a rock model demoted still persons: see docs)
L2 = 1.0  # ridge penalty on the standardised coefficients
MIN_DURATION_S = 2.0  # as [classify] min_duration_s: shorter tracks are not classified themselves
MODEL_FEATURES = tuple(f for f in FEATURES if f not in ("contrast", "depression_deg"))  # see the docstring
QUADRATIC = ("size_m", "long_m")  # an animal is bigger than a standing person and smaller than a lying one


def mission_params(seed: int, duration_s: float):  # noqa: ANN201 - SimulationParams
    """Mixed clutter drawn from the seed (the scene itself is drawn by the simulator from the same seed)."""
    from analyzer.simulate import SimulationParams

    rng = np.random.default_rng(10_000 + seed)
    pitch_min = float(rng.uniform(-90.0, -70.0))
    return replace(
        SimulationParams(),
        seed=seed,
        duration_s=duration_s,
        n_persons=int(rng.integers(3, 7)),
        n_walking=int(rng.integers(1, 3)),
        n_under_canopy=int(rng.integers(0, 2)),
        n_canopy=int(rng.integers(2, 7)),
        n_animals=int(rng.integers(2, 6)),  # placed after persons and crowns, where room is left
        n_rocks=int(rng.integers(10, 30)),
        altitude_m=float(rng.uniform(40.0, 70.0)),
        gimbal_pitch_min_deg=pitch_min,
        gimbal_pitch_max_deg=float(rng.uniform(pitch_min + 5.0, -55.0)),
    )


def _truth_boxes(truth: Path) -> pd.DataFrame:
    persons = read_mot_truth(truth / "gt.txt").assign(kind=PERSON)
    clutter = pd.read_csv(truth / "clutter_gt.txt", header=None)
    clutter = pd.DataFrame(
        {
            "frame": clutter[0].astype(int) - 1,
            "id": clutter[1].astype(int),
            "x1": clutter[2].astype(float),
            "y1": clutter[3].astype(float),
            "x2": (clutter[2] + clutter[4]).astype(float),
            "y2": (clutter[3] + clutter[5]).astype(float),
            "kind": clutter[7].map({2: ANIMAL, 3: ROCK}).fillna(OTHER),
        }
    )
    return pd.concat([persons[clutter.columns], clutter], ignore_index=True)


def label_tracks(tracks: pd.DataFrame, truth: Path) -> pd.DataFrame:
    """(video, track_id, label, truth_id): the truth object a track's matched boxes overlap in most frames."""
    boxes = _truth_boxes(truth)
    by_frame = {f: g for f, g in boxes.groupby("frame")}
    ever = tracks.groupby(["video", "track_id"])["confirmed"].transform("any")
    obs = tracks[ever & tracks["matched"]]
    votes: dict[tuple[str, int], dict[tuple[str, int], int]] = {}
    for frame, g in obs.groupby("frame"):
        t = by_frame.get(frame)
        keys = list(zip(g["video"], g["track_id"], strict=True))
        if t is None:
            best = [(OTHER, 0)] * len(g)
        else:
            iou = box_iou(g[["x1", "y1", "x2", "y2"]].to_numpy(float), t[["x1", "y1", "x2", "y2"]].to_numpy(float))
            j = iou.argmax(axis=1)
            ok = iou[np.arange(len(g)), j] >= LABEL_IOU
            best = [(t["kind"].iloc[k], int(t["id"].iloc[k])) if o else (OTHER, 0) for k, o in zip(j, ok, strict=True)]
        for key, b in zip(keys, best, strict=True):
            votes.setdefault(key, {}).setdefault(b, 0)
            votes[key][b] += 1
    rows = []
    for (video, track_id), v in votes.items():
        (kind, truth_id), n = max(v.items(), key=lambda kv: kv[1])
        if n * 2 < sum(v.values()):
            kind, truth_id = OTHER, 0
        rows.append((video, int(track_id), kind, truth_id))
    return pd.DataFrame(rows, columns=["video", "track_id", "label", "truth_id"])


def run_tracks(run_dir: Path) -> pd.DataFrame:
    """The classifier's track table of a run directory (tracks.parquet, telemetry.parquet, run.json)."""
    doc = json.loads((run_dir / "run.json").read_text())
    geo = doc["pipeline"]["resolved"].get("geolocate", {})
    plane = float(geo.get("ground_elevation_m", 0.0)) + float(geo.get("target_height_m", 0.5))
    tel = pd.read_parquet(run_dir / "telemetry.parquet")
    cams = {v: g.set_index("frame")[["east_m", "north_m", "up_m"]] for v, g in tel.groupby("video")}
    focal = {v["video"]: (float(v["camera"]["fx"]), float(v["camera"]["fy"])) for v in doc["videos"]}
    pad = detector_pad_px(doc["pipeline"]["resolved"].get("detect", {}))
    ids = pd.DataFrame(doc["reid"]["tracks"]) if "reid" in doc else None
    return track_table(pd.read_parquet(run_dir / "tracks.parquet"), cams, focal, plane, pad, ids)


def seed_records(seed: int, work: Path, duration_s: float, pipeline: str | None = None) -> pd.DataFrame:
    """Simulate, analyse (classifier off) and label one seed; the run is kept in ``work`` (features are
    recomputed from it each time, so a change of the features needs no new simulation)."""
    out, labels_csv = work / f"run-{seed}", work / f"labels-{seed}.csv"
    if not labels_csv.is_file():
        from analyzer.config import load_pipeline
        from analyzer.mission import discover_sorties
        from analyzer.run import run_mission
        from analyzer.simulate import simulate_mission

        mission = simulate_mission(work / f"mission-{seed}", mission_params(seed, duration_s), force=True)
        overrides = {"classify": {"enabled": False}, "output": {"clips": False, "thumbnails": False}}
        run_mission(discover_sorties(mission.video), out, load_pipeline(pipeline, overrides), force=True, argv=[])
        label_tracks(pd.read_parquet(out / "tracks.parquet"), mission.truth_dir).to_csv(labels_csv, index=False)
    labels = pd.read_csv(labels_csv).rename(columns={"label": "truth"})
    return run_tracks(out).merge(labels, on=["video", "track_id"], how="left").assign(seed=seed)


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = L2, iters: int = 50) -> LogisticModel:
    """Standardise, add the squared ``QUADRATIC`` terms, then Newton's method on the penalised log-likelihood
    (intercept not penalised)."""
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    shell = LogisticModel(
        MODEL_FEATURES,
        tuple(mean),
        tuple(scale),
        0.0,
        (0.0,) * len(MODEL_FEATURES),
        0.5,
        quadratic=QUADRATIC,
        coef_quadratic=(0.0,) * len(QUADRATIC),
    )
    z = np.column_stack([np.ones(len(x)), shell.design(x)])
    w = np.zeros(z.shape[1])
    penalty = np.full(z.shape[1], l2)
    penalty[0] = 0.0
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-(z @ w)))
        grad = z.T @ (p - y) + penalty * w
        hess = (z * (p * (1 - p))[:, None]).T @ z + np.diag(penalty)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.abs(step).max() < 1e-9:
            break
    n = len(MODEL_FEATURES)
    return replace(shell, intercept=float(w[0]), coef=tuple(w[1 : n + 1]), coef_quadratic=tuple(w[n + 1 :]))


def training_rows(records: pd.DataFrame, label: str) -> pd.Series:
    """Person tracks and ``label`` tracks long enough to be classified."""
    return (
        records["truth"].isin([PERSON, label])
        & (records["duration_s"] >= MIN_DURATION_S)
        & records[list(FEATURES)].notna().all(axis=1)
    )


DOMAIN = ("range_m", "depression_deg")
DOMAIN_QUANTILES = (0.01, 0.99)


def fit_rows(records: pd.DataFrame, label: str) -> LogisticModel:
    """The ``label``-vs-person model fitted on ``records``' training rows, its domain the 1-99 % range of their
    views."""
    fit = records[training_rows(records, label)]
    model = fit_logistic(fit[list(MODEL_FEATURES)].to_numpy(float), (fit["truth"] == label).to_numpy(float))
    lo, hi = DOMAIN_QUANTILES
    domain = tuple((c, round(float(fit[c].quantile(lo)), 2), round(float(fit[c].quantile(hi)), 2)) for c in DOMAIN)
    return replace(model, label=label, domain=domain)


def cross_validate(records: pd.DataFrame, labels: tuple[str, ...]) -> pd.DataFrame:
    """Every record with its held-out pooled probability per label (``p_<label>``): each model fitted on the
    other seeds."""
    out = []
    for seed in sorted(records["seed"].unique()):
        held = records[records["seed"] == seed].copy()
        for label in labels:
            model = replace(fit_rows(records[records["seed"] != seed], label), threshold=0.5)
            held[f"p_{label}"] = decide(held, (model,), MIN_DURATION_S)["group_probability"].to_numpy()
        out.append(held)
    return pd.concat(out, ignore_index=True)


def groups(decided: pd.DataFrame, labels: tuple[str, ...]) -> pd.DataFrame:
    """One row per (seed, group): its pooled probabilities and its truth (the truth of most of its frames)."""
    rows = []
    for (seed, group), g in decided.groupby(["seed", "group"]):
        truth = str(g.groupby("truth")["n_frames"].sum().idxmax())
        rows.append((seed, group, truth, len(g), *(g[f"p_{label}"].iloc[0] for label in labels)))
    return pd.DataFrame(rows, columns=["seed", "group", "truth", "tracks", *(f"p_{label}" for label in labels)])


def thresholds(decided: pd.DataFrame, labels: tuple[str, ...], margin: float) -> dict[str, float]:
    """Per label: ``margin`` log-odds above the largest held-out pooled probability of a person — an individual
    whose frames are mostly a person's, or a person track long enough to be classified itself, in whatever group
    re-identification put it. (A fragment too short to classify that re-identification wrongly joined to an
    animal follows the animal; the report counts such tracks.)"""
    g = groups(decided, labels)
    classified = decided["duration_s"].fillna(0.0) >= MIN_DURATION_S
    out = {}
    for label in labels:
        tracks = decided.loc[(decided["truth"] == PERSON) & classified, f"p_{label}"]
        top = float(pd.concat([tracks, g.loc[g["truth"] == PERSON, f"p_{label}"]]).dropna().max())
        top = min(max(top, 1e-6), 1 - 1e-6) if np.isfinite(top) else 0.5
        out[label] = float(1.0 / (1.0 + np.exp(-(np.log(top / (1 - top)) + margin))))
    return out


def rates(decided: pd.DataFrame, thr: dict[str, float]) -> dict[str, dict[str, dict[str, int]]]:
    """Demoted (by any label's model) and kept, per truth, counted as tracks and as individuals (groups)."""
    out: dict[str, dict[str, dict[str, int]]] = {"tracks": {}, "individuals": {}}
    labels = tuple(thr)
    for unit, table in (("tracks", decided), ("individuals", groups(decided, labels))):
        hit = np.zeros(len(table), bool)
        for label, t in thr.items():
            hit |= table[f"p_{label}"].fillna(0.0).to_numpy() >= t
        for truth in (PERSON, ANIMAL, ROCK, OTHER):
            sel = (table["truth"] == truth).to_numpy()
            out[unit][truth] = {"total": int(sel.sum()), "demoted": int(hit[sel].sum()), "kept": int((~hit[sel]).sum())}
    return out


def demoted_persons(decided: pd.DataFrame, thr: dict[str, float]) -> list[dict[str, Any]]:
    """The held-out person tracks some label's threshold demotes (with their group), for the report."""
    hit = np.zeros(len(decided), bool)
    for label, t in thr.items():
        hit |= decided[f"p_{label}"].fillna(0.0).to_numpy() >= t
    rows = decided[hit & (decided["truth"] == PERSON).to_numpy()]
    return [
        {
            "seed": int(r.seed),
            "track_id": int(r.track_id),
            "n_frames": int(r.n_frames),
            "duration_s": round(float(r.duration_s), 2),
        }
        for r in rows.itertuples()
    ]


SHAPE_FEATURES = ("size_m", "long_m", "short_m", "log_elong")


def hituav_shapes(images: Path, annotations: Path, detect_table: dict[str, Any] | None = None) -> pd.DataFrame:
    """Per annotated HIT-UAV person: the shape features of its box at the view its file name states (the same
    slant sample distance as the pipeline's; annotated boxes are tight, so no detector margin is taken off).
    With ``detect_table``, the boxes are instead that detector's detections matching a person at IoU >= 0.2
    (its margin taken off): what the classifier would see of these persons."""
    import cv2

    from analyzer.classify.features import per_frame_extent
    from analyzer.detect.base import FrameContext
    from analyzer.detect.registry import build_detector
    from analyzer.evaluation.coco import load_annotations
    from analyzer.evaluation.detector_eval import hituav_view, parse_hituav_name

    detector = None if detect_table is None else build_detector(detect_table)
    pad = 0.0 if detect_table is None else detector_pad_px(detect_table)
    rows = []
    for i, img in enumerate(load_annotations(annotations).images):
        meta = parse_hituav_name(img.file_name)
        boxes = img.xyxy[img.class_id == 0].astype(np.float64)
        if meta is None or not len(boxes):
            continue
        view = hituav_view(meta["altitude_m"], meta["camera_angle_deg"], img.width, img.height)
        if detector is not None:
            image8 = cv2.imread(str(images / img.file_name), cv2.IMREAD_GRAYSCALE)
            dets = detector.detect(FrameContext(index=i, t_ns=0, image8=image8, raw=image8, view=view))
            dets_xyxy = dets.xyxy[dets.class_id == 0].astype(np.float64)
            iou = box_iou(dets_xyxy, boxes)
            boxes = dets_xyxy[(iou >= LABEL_IOU).any(axis=1)] if iou.size else np.zeros((0, 4))
            if not len(boxes):
                continue
        ground = view.pixels_to_ground((boxes[:, :2] + boxes[:, 2:]) / 2, 0.5)
        cams = np.tile(view.center_enu, (len(boxes), 1))
        w, h, depression, range_m = per_frame_extent(
            boxes, ground, cams, view.intrinsics.fx, view.intrinsics.fy, 0.5, pad
        )
        long_m, short_m = np.maximum(w, h), np.minimum(w, h)
        for k in range(len(boxes)):
            rows.append(
                (
                    img.file_name,
                    meta["altitude_m"],
                    np.sqrt(w[k] * h[k]),
                    long_m[k],
                    short_m[k],
                    np.log(long_m[k] / short_m[k]),
                    depression[k],
                    range_m[k],
                )
            )
    return pd.DataFrame(rows, columns=["file", "altitude_m", *SHAPE_FEATURES, "depression_deg", "range_m"])


def hituav_check(models: tuple[LogisticModel, ...], records: pd.DataFrame, shapes: pd.DataFrame) -> dict[str, Any]:
    """The models' decision on real persons' box shapes (and the depression they were seen at), the other
    features at the simulated still persons' medians (HIT-UAV has stills: no motion, no hot-spot contrast): the
    fraction on the person side (outside a model's domain it demotes nothing), overall, inside the domain, by
    camera depression and by altitude."""
    still = records[training_rows(records, ANIMAL) & (records["truth"] == PERSON) & (records["speed_mps"] < 0.5)]
    x = pd.DataFrame({f: np.full(len(shapes), float(still[f].median())) for f in FEATURES})
    for f in (*SHAPE_FEATURES, "depression_deg"):
        x[f] = shapes[f].to_numpy()
    inside = np.zeros(len(shapes), bool)
    person_side = np.ones(len(shapes), bool)
    for model in models:
        here = model.in_domain(shapes)
        inside |= here
        person_side &= ~here | (model.probability(x[list(model.features)].to_numpy(float)) < model.threshold)
    bands = pd.cut(shapes["depression_deg"], [0, 45, 60, 75, 91], right=False)
    by_band = {
        f"{int(b.left)}-{int(b.right)} deg": {
            "persons": int(m.sum()),
            "person_side": round(float(person_side[m].mean()), 4),
        }
        for b in bands.cat.categories
        if (m := (bands == b).to_numpy()).any()
    }

    def q(values: pd.Series) -> list[float]:
        return [round(float(v), 3) for v in values.quantile([0.05, 0.5, 0.95])]

    sim = records[training_rows(records, ANIMAL) | training_rows(records, ROCK)]
    by_altitude = {
        str(int(a)): round(float(person_side[(shapes["altitude_m"] == a).to_numpy()].mean()), 4)
        for a in sorted(shapes["altitude_m"].unique())
    }
    return {
        "persons": len(shapes),
        "in_model_domain": int(inside.sum()),
        "person_side_fraction": round(float(person_side.mean()), 4),
        "person_side_fraction_in_domain": round(float(person_side[inside].mean()), 4) if inside.any() else None,
        "by_altitude_m": by_altitude,
        "by_depression": by_band,
        "quantiles_5_50_95": {
            "hituav_persons": {f: q(shapes[f]) for f in SHAPE_FEATURES},
            "simulated_person_tracks": {f: q(sim.loc[sim["truth"] == PERSON, f]) for f in SHAPE_FEATURES},
            "simulated_animal_tracks": {f: q(sim.loc[sim["truth"] == ANIMAL, f]) for f in SHAPE_FEATURES},
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, required=True, help="folder for the simulated sorties, runs and caches")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(100, 132)))
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--margin", type=float, default=0.5, help="log-odds above the largest held-out person")
    ap.add_argument("--report", type=Path, default=None, help="also write the report as JSON here")
    ap.add_argument("--no-write", action="store_true", help="do not write the model file")
    ap.add_argument("--hituav", type=Path, default=None, help="HIT-UAV root (images/val, annotations/val.json)")
    ap.add_argument("--pipeline", default=None, help="pipeline the sorties are analysed with (default sar-default)")
    ap.add_argument("--model-out", type=Path, default=MODEL_PATH, help="model file written (default: the shipped one)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    bad = sorted(set(args.seeds) & RESERVED_SEEDS)
    if bad:
        ap.error(f"seeds {bad} are reserved for the demo, seed 11 and the tests")
    args.work.mkdir(parents=True, exist_ok=True)
    records = pd.concat(
        [seed_records(s, args.work, args.duration, args.pipeline) for s in args.seeds], ignore_index=True
    )
    decided = cross_validate(records, NON_PERSON)
    thr = thresholds(decided, NON_PERSON, args.margin)
    models = tuple(replace(fit_rows(records, label), threshold=thr[label]) for label in NON_PERSON)
    held = rates(decided, thr)

    def share(unit: str, truth: str, what: str) -> float:
        return round(held[unit][truth][what] / max(held[unit][truth]["total"], 1), 4)

    report = {
        "seeds": args.seeds,
        "duration_s": args.duration,
        "thresholds": thr,
        "margin_logit": args.margin,
        "held_out": held,
        "held_out_person_kept": {u: share(u, PERSON, "kept") for u in ("individuals", "tracks")},
        "held_out_animal_demoted": {u: share(u, ANIMAL, "demoted") for u in ("individuals", "tracks")},
        "held_out_rock_demoted": {u: share(u, ROCK, "demoted") for u in ("individuals", "tracks")},
        "held_out_person_tracks_demoted": demoted_persons(decided, thr),
        "held_out_at_0.5": rates(decided, dict.fromkeys(NON_PERSON, 0.5)),
        "models": [m.to_dict() for m in models],
    }
    if args.hituav is not None:
        from analyzer.config import load_pipeline

        images, annotations = args.hituav / "images" / "val", args.hituav / "annotations" / "val.json"
        report["hituav_val_persons"] = hituav_check(models, records, hituav_shapes(images, annotations))
        detected = hituav_shapes(images, annotations, load_pipeline(args.pipeline).table("detect"))
        report["hituav_val_persons_as_detected"] = hituav_check(models, records, detected)
    json.dump(report, sys.stdout, indent=2)
    sys.stdout.write("\n")
    if args.report:
        args.report.write_text(json.dumps(report, indent=2) + "\n")
    if not args.no_write:
        provenance = {
            "tool": "tools/fit_object_classifier.py",
            "seeds": args.seeds,
            "duration_s": args.duration,
            "margin_logit": args.margin,
            "pipeline": args.pipeline or "sar-default",
            "held_out": held,
        }
        save_models(models, args.model_out, provenance)
        log.info("model -> %s", args.model_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
