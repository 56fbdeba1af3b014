"""Evaluate any Detector on an annotated still-image set (HIT-UAV or COCO JSON).

The report holds COCO AP50 and AP50:95 per class, precision/recall/F1 at an operating point (IoU 0.2, score
>= 0.2), the same broken down by daylight and altitude band (parsed from HIT-UAV file names; ``unknown``
otherwise), and the detector's frames/s (time inside ``detect`` only).

HIT-UAV file names are ``<daylight>_<altitude m>_<camera angle deg>_<?>_<id>.jpg``. ``daylight`` 0 = day,
1 = night: judged from the images (flag-0 frames show sun-cast shadows of trees and warm sunlit roads, flag-1
frames show cold grass and no shadows). The camera angle is the depression below the horizon (90 = nadir).
Each frame gets a CameraView for that altitude and angle (yaw 0, level ground at take-off height) with the
HIT-UAV camera *assumed* to be a DJI Zenmuse XT2 640x512 with the 25 mm lens (HFOV 25 deg): the measured car
lengths at nadir (70..110 px from 60..130 m for ~4.6 m cars) imply HFOV 17..25 deg, which rules out the
wider 9/13/19 mm lenses.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from analyzer.detect.base import Detector, FrameContext
from analyzer.errors import InputError
from analyzer.evaluation.coco import (
    IOU_THRESHOLDS,
    GroundTruth,
    GroundTruthImage,
    MatchResult,
    average_precision,
    load_annotations,
    match_detections,
    precision_recall_counts,
)
from analyzer.geo.camera import CameraView, rotation_enu_from_cam
from analyzer.records import CameraPose, Intrinsics
from analyzer.sources.images import read_image
from analyzer.sources.palette import WHITE_HOT, PaletteDecoder

OPERATING_IOU = 0.2
OPERATING_SCORE = 0.2
HITUAV_HFOV_DEG = 25.0  # Zenmuse XT2 640, 25 mm lens (assumption, see the module docstring)
HITUAV_NAME = re.compile(r"^(?P<daylight>[01])_(?P<alt>\d+)_(?P<angle>\d+)_\d+_\d+\.\w+$")
DAYLIGHT_NAMES = {"0": "day", "1": "night"}
ALTITUDE_BANDS_M = ((85.0, "60-80 m"), (115.0, "90-110 m"), (math.inf, "120-130 m"))  # (upper edge, label)
UNKNOWN = "unknown"


def parse_hituav_name(file_name: str) -> dict[str, Any] | None:
    """``{"daylight", "altitude_m", "camera_angle_deg"}`` from a HIT-UAV file name, or None."""
    m = HITUAV_NAME.match(Path(file_name).name)
    if m is None:
        return None
    return {
        "daylight": DAYLIGHT_NAMES[m["daylight"]],
        "altitude_m": float(m["alt"]),
        "camera_angle_deg": float(m["angle"]),
    }


def altitude_band(altitude_m: float | None) -> str:
    if altitude_m is None or not math.isfinite(altitude_m):
        return UNKNOWN
    return next(label for edge, label in ALTITUDE_BANDS_M if altitude_m < edge)


def hituav_view(altitude_m: float, camera_angle_deg: float, width: int, height: int) -> CameraView:
    """The assumed camera at ``altitude_m`` above flat ground, looking ``camera_angle_deg`` below the horizon."""
    intrinsics = Intrinsics.from_hfov(width, height, HITUAV_HFOV_DEG, name="assumed Zenmuse XT2 25 mm")
    pose = CameraPose(
        t_ns=0,
        lat_deg=math.nan,
        lon_deg=math.nan,
        alt_rel_m=altitude_m,
        alt_msl_m=math.nan,
        aircraft_roll_deg=0.0,
        aircraft_pitch_deg=0.0,
        aircraft_yaw_deg=0.0,
        gimbal_roll_deg=0.0,
        gimbal_pitch_deg=-camera_angle_deg,
        gimbal_yaw_deg=0.0,
    )
    return CameraView(intrinsics, rotation_enu_from_cam(pose), np.array([0.0, 0.0, altitude_m]))


def _category_for_detector_class(gt: GroundTruth, class_names: dict[int, str] | None) -> dict[int, int]:
    """Detector class id -> dataset category id (by name when ``class_names`` is given, else identity)."""
    if class_names is None:
        return {cid: cid for cid in gt.categories}
    by_name = {name.lower(): cid for cid, name in gt.categories.items()}
    return {k: by_name[v.lower()] for k, v in class_names.items() if v.lower() in by_name}


def _prf(tp: int, fp: int, fn: int) -> dict[str, float | int]:
    precision = tp / (tp + fp) if tp + fp else math.nan
    recall = tp / (tp + fn) if tp + fn else math.nan
    f1 = 2 * precision * recall / (precision + recall) if tp else (0.0 if tp + fp + fn else math.nan)
    return {"tp": tp, "fp": fp, "fn": fn, "precision": precision, "recall": recall, "f1": f1}


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return value


@dataclass
class _Matches:
    """Per image and category: the detections matched for AP and at the operating IoU; image groups; detect time."""

    ap: dict[int, list[MatchResult]]
    op: dict[int, list[MatchResult]]
    groups: dict[str, dict[str, list[int]]]
    detect_ns: int = 0


def evaluate_detector(
    detector: Detector,
    images_dir: Path,
    annotations_path: Path,
    *,
    limit: int | None = None,
    class_names: dict[int, str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    palette: str = WHITE_HOT,
) -> dict[str, Any]:
    """Run ``detector`` on every annotated image and return a JSON-serialisable report (NaN -> None).

    ``class_names`` names the detector's class ids so they are matched to the dataset's categories by name
    (case-insensitive); without it a detector class id must equal the category id (true for HIT-UAV and the
    shipped model). ``progress(done, total)`` is called after each image. ``palette``: how the images encode
    temperature (``[source] palette``; white-hot images are read as 8-bit gray, as before palettes existed).
    """
    images_dir = Path(images_dir)
    gt = load_annotations(Path(annotations_path))
    images = gt.images[: limit if limit is not None else None]
    read = _image_reader(palette)
    m = _match_images(detector, images_dir, gt, images, _category_for_detector_class(gt, class_names), progress, read)

    def summarise(indices: list[int]) -> dict[str, Any]:
        return _summarise(gt, m, indices)

    per_class = summarise(list(range(len(images))))
    with_gt = [v for v in per_class.values() if v["n_gt"] > 0]
    report = {
        "detector": getattr(detector, "name", type(detector).__name__),
        "annotations": str(annotations_path),
        "images_dir": str(images_dir),
        "n_images": len(images),
        "categories": {str(c): gt.categories[c] for c in sorted(gt.categories)},
        "iou_thresholds": [float(t) for t in IOU_THRESHOLDS],
        "operating_point": {"iou": OPERATING_IOU, "score": OPERATING_SCORE},
        "per_class": per_class,
        "mean": {
            "map50": float(np.mean([v["ap50"] for v in with_gt])) if with_gt else math.nan,
            "map50_95": float(np.mean([v["ap50_95"] for v in with_gt])) if with_gt else math.nan,
        },
        "breakdown": {
            kind: {
                name: {"n_images": len(idx), "per_class": summarise(idx)}
                for name, idx in sorted(g.items(), key=_group_order)
            }
            for kind, g in m.groups.items()
        },
        "timing": {
            "frames": len(images),
            "detect_s": m.detect_ns / 1e9,
            "fps": len(images) / (m.detect_ns / 1e9) if m.detect_ns else math.nan,
        },
        "assumptions": {
            "camera": f"HIT-UAV views: assumed Zenmuse XT2 640x512, HFOV {HITUAV_HFOV_DEG} deg",
            "daylight": "HIT-UAV name flag 0 = day, 1 = night",
        },
    }
    return _nan_to_none(report)


def _image_reader(palette: str) -> Callable[[Path], np.ndarray | None]:
    """8-bit white-hot levels of an image file (None: unreadable)."""
    if palette == WHITE_HOT:
        return lambda path: cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    decoder = PaletteDecoder(palette)

    def read(path: Path) -> np.ndarray | None:
        if not path.is_file():
            return None
        image = read_image(path, decoder)
        if image.dtype != np.uint8:
            raise InputError(path, "a 16-bit image: the detector evaluation reads 8-bit frames")
        return image

    return read


def _match_images(
    detector: Detector,
    images_dir: Path,
    gt: GroundTruth,
    images: tuple[GroundTruthImage, ...],
    to_category: dict[int, int],
    progress: Callable[[int, int], None] | None,
    read: Callable[[Path], np.ndarray | None],
) -> _Matches:
    """Detect on each image (its camera from the HIT-UAV file name where it has one) and match per category."""
    categories = sorted(gt.categories)
    m = _Matches({c: [] for c in categories}, {c: [] for c in categories}, {"daylight": {}, "altitude": {}})
    for i, gti in enumerate(images):
        path = images_dir / gti.file_name
        image8 = read(path)
        if image8 is None:
            raise InputError(path, "cannot read image named in the annotations")
        meta = parse_hituav_name(gti.file_name)
        view = None
        if meta is not None:
            view = hituav_view(meta["altitude_m"], meta["camera_angle_deg"], image8.shape[1], image8.shape[0])
        m.groups["daylight"].setdefault(meta["daylight"] if meta else UNKNOWN, []).append(i)
        m.groups["altitude"].setdefault(altitude_band(meta["altitude_m"] if meta else None), []).append(i)
        ctx = FrameContext(index=i, t_ns=0, image8=image8, raw=image8, view=view)
        t0 = time.perf_counter_ns()
        dets = detector.detect(ctx)
        m.detect_ns += time.perf_counter_ns() - t0
        det_category = np.array([to_category.get(int(c), -1) for c in dets.class_id], np.int64)
        for c in categories:
            sel = det_category == c
            gt_boxes = gti.xyxy[gti.class_id == c]
            m.ap[c].append(match_detections(dets.xyxy[sel], dets.score[sel], gt_boxes, gti.ignore_xyxy))
            m.op[c].append(
                match_detections(dets.xyxy[sel], dets.score[sel], gt_boxes, gti.ignore_xyxy, np.array([OPERATING_IOU]))
            )
        if progress is not None:
            progress(i + 1, len(images))
    return m


def _summarise(gt: GroundTruth, m: _Matches, indices: list[int]) -> dict[str, Any]:
    """Per category over the images ``indices``: AP50, AP50:95 and P/R/F1 at the operating point."""
    out: dict[str, Any] = {}
    for c in sorted(gt.categories):
        ap = average_precision([m.ap[c][i] for i in indices])
        counts = precision_recall_counts([m.op[c][i] for i in indices], OPERATING_SCORE)
        n_gt = sum(m.ap[c][i].n_gt for i in indices)
        out[gt.categories[c]] = {
            "category_id": c,
            "n_gt": n_gt,
            "ap50": float(ap[0]),
            "ap50_95": float(np.mean(ap)) if n_gt else math.nan,
            **_prf(*counts),
        }
    return out


def _group_order(item: tuple[str, list[int]]) -> tuple[int, str]:
    order = [*DAYLIGHT_NAMES.values(), *(label for _, label in ALTITUDE_BANDS_M), UNKNOWN]
    return (order.index(item[0]) if item[0] in order else len(order), item[0])


def _fmt(value: Any, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def format_detector_table(report: dict[str, Any]) -> str:
    """A plain-text summary of :func:`evaluate_detector`'s report."""
    op = report["operating_point"]
    head = f"P/R/F1 @ IoU {op['iou']:g}, score >= {op['score']:g}"
    lines = [
        f"detector {report['detector']} on {report['n_images']} images ({report['annotations']})",
        f"{'class':<14}{'n_gt':>6}{'AP50':>8}{'AP50:95':>9}{'P':>8}{'R':>8}{'F1':>8}   {head}",
    ]
    for name, v in report["per_class"].items():
        lines.append(
            f"{name:<14}{v['n_gt']:>6}{_fmt(v['ap50']):>8}{_fmt(v['ap50_95']):>9}"
            f"{_fmt(v['precision']):>8}{_fmt(v['recall']):>8}{_fmt(v['f1']):>8}"
        )
    mean = report["mean"]
    lines.append(f"{'mean':<14}{'':>6}{_fmt(mean['map50']):>8}{_fmt(mean['map50_95']):>9}")
    for kind, groups in report["breakdown"].items():
        lines.append(f"by {kind}:")
        for group, g in groups.items():
            cells = []
            for name, v in g["per_class"].items():
                if v["n_gt"]:
                    cells.append(f"{name} AP50 {_fmt(v['ap50'])} R {_fmt(v['recall'], 2)} P {_fmt(v['precision'], 2)}")
            lines.append(f"  {group:<10} {g['n_images']:>4} img  " + "; ".join(cells))
    timing = report["timing"]
    speed = _fmt(timing["fps"], 1)
    lines.append(f"speed: {speed} frames/s ({timing['frames']} frames, {_fmt(timing['detect_s'], 2)} s)")
    return "\n".join(lines)
