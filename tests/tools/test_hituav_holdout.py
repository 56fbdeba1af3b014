"""tools/hituav_holdout.py: the trainer's held-out draw, written as a HIT-UAV annotation file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analyzer.evaluation.coco import load_annotations


@pytest.fixture(scope="module")
def hh(load_tool):
    return load_tool("hituav_holdout")


def hituav_doc(n_images: int) -> dict:
    images = [{"filename": f"0_60_30_0_{i:05d}.jpg", "height": 512, "width": 640, "id": i} for i in range(n_images)]
    boxes = [{"image_id": i, "bbox": [10, 10, 5, 8], "category_id": i % 2, "id": i} for i in range(n_images)]
    return {"images": images[::-1], "categories": [{"id": 0, "name": "Person"}, {"id": 1, "name": "Car"}],
            "annotation": boxes}  # fmt: skip


def test_the_draw_is_the_trainers_over_the_sorted_names(hh) -> None:
    names = [f"img{i:03d}.jpg" for i in range(50)]
    expected = set(np.random.default_rng(7).choice(sorted(names), 10, replace=False).tolist())
    assert hh.holdout_names(names[::-1], seed=7, n=10) == expected
    assert hh.holdout_names(names, seed=8, n=10) != expected


def test_the_file_keeps_only_the_held_out_images_and_their_boxes_and_loads(hh, tmp_path) -> None:
    doc = hituav_doc(40)
    subset = hh.holdout_annotations(doc, seed=3, n=12)
    kept = {im["id"] for im in subset["images"]}
    assert len(kept) == 12
    assert {a["image_id"] for a in subset["annotation"]} == kept
    assert subset["categories"] == doc["categories"]
    path = tmp_path / "holdout.json"
    assert hh.main(["--data", str(write_dataset(tmp_path, doc)), "--out", str(path), "--seed", "3", "--n", "12"]) == 0
    assert json.loads(path.read_text()) == subset
    assert len(load_annotations(path).images) == 12


def write_dataset(root, doc: dict):
    (root / "annotations").mkdir()
    (root / "annotations" / "train.json").write_text(json.dumps(doc))
    return root
