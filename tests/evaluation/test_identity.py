"""Re-identification evaluation on a hand-made gallery whose CMC and mAP are worked out below."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analyzer.evaluation.identity import retrieval_metrics, with_person_ids
from analyzer.reid import RelinkParams

NS = 1_000_000_000
# track id: (true identity or None, start s, end s, east m, appearance angle deg)
TRACKS = {
    1: ("A", 0, 1, 0.0, 0.0),
    2: ("B", 0, 1, 20.0, 5.0),  # beside track 1, looks like it
    3: ("A", 5, 6, 0.5, 10.0),
    4: ("B", 5, 6, 20.5, 40.0),
    5: (None, 5, 6, 1.0, 2.0),  # a warm rock next to A: a distractor that looks like A
}


def _gallery():
    rows = [
        {"video": "v.mp4", "track_id": t, "frame": f, "t_ns": s * NS, "class_id": 0, "east_m": east,
         "north_m": 0.0, "matched": True}
        for t, (_, t0, t1, east, _) in TRACKS.items()
        for f, s in ((t0 * 10, t0), (t1 * 10, t1))
    ]  # fmt: skip
    identities = pd.DataFrame(
        [{"video": "v.mp4", "track_id": t, "truth_id": ord(i)} for t, (i, *_) in TRACKS.items() if i]
    )
    angle = {t: np.radians(a) for t, (*_, a) in TRACKS.items()}
    descriptors = {("v.mp4", t): np.array([[np.cos(a), np.sin(a)]]) for t, a in angle.items()}
    return pd.DataFrame(rows), identities, descriptors


def test_cmc_and_map_on_a_known_gallery():
    tracks, identities, descriptors = _gallery()
    m = retrieval_metrics(tracks, identities, descriptors, RelinkParams())
    assert m["tracks"] == 5 and m["distractors"] == 1
    # Appearance only (tracks overlapping the query in time are not in its gallery):
    #   q1 (A,  0 deg) vs 3, 4, 5 -> 5 (2), 3 (10), 4 (40): first hit rank 2, AP 1/2
    #   q2 (B,  5 deg) vs 3, 4, 5 -> 5 (3), 3 (5), 4 (35):  rank 3, AP 1/3
    #   q3 (A, 10 deg) vs 1, 2    -> 2 (5), 1 (10):         rank 2, AP 1/2
    #   q4 (B, 40 deg) vs 1, 2    -> 2 (35), 1 (40):        rank 1, AP 1
    app = m["appearance"]
    assert app["queries"] == 4 and app["mean_gallery"] == 2.5
    assert app["rank1"] == pytest.approx(0.25) and app["rank5"] == pytest.approx(1.0)
    assert app["map"] == pytest.approx(round((1 / 2 + 1 / 3 + 1 / 2 + 1) / 4, 4))
    # With the relink's ground gate (8 m) every other person lies 19+ m away: each query retrieves its match first
    # (q1: track 3 at 0.5 m beats the rock at 1 m on the combined cost).
    gated = m["appearance_ground"]
    assert (gated["rank1"], gated["rank5"], gated["map"]) == (1.0, 1.0, 1.0)


def test_a_gated_out_match_is_a_miss():
    tracks, identities, descriptors = _gallery()
    m = retrieval_metrics(tracks, identities, descriptors, RelinkParams(merge_distance_m=0.4))
    # Nothing lies within 0.4 m of anything: no query retrieves anything.
    assert m["appearance_ground"]["rank5"] == 0.0 and m["appearance_ground"]["map"] == 0.0


def test_no_descriptors_no_retrieval():
    tracks, identities, _ = _gallery()
    assert retrieval_metrics(tracks, identities, {}, RelinkParams()) is None


def test_with_person_ids_gives_unseen_tracks_ids_of_their_own():
    tracks = pd.DataFrame({"video": ["v"] * 4, "track_id": [1, 2, 3, 3], "frame": [0, 0, 1, 2]})
    person_ids = pd.DataFrame({"video": ["v", "v"], "track_id": [1, 2], "person_id": [1, 1]})
    out = with_person_ids(tracks, person_ids)
    assert out["track_id"].tolist() == [1, 1, 2, 2]
    assert out["frame"].tolist() == [0, 0, 1, 2]
