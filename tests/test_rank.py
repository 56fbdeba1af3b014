import numpy as np
import pandas as pd

from analyzer.geo.geolocate import GeolocationParams
from analyzer.geo.local import LocalFrame
from analyzer.rank import RankParams, build_candidates, faint_tracks, group_by_place, summarize_tracks

FPS = 10
NS = 1_000_000_000


def _track(video, tid, f0, n, east, north, score=0.8, contrast=30.0, confirmed=True, noise=0.3, seed=0):
    rng = np.random.default_rng(seed)
    frames = np.arange(f0, f0 + n)
    return pd.DataFrame(
        {
            "video": video,
            "frame": frames,
            "t_ns": frames * (NS // FPS),
            "track_id": tid,
            "x1": 100.0,
            "y1": 100.0,
            "x2": 110.0,
            "y2": 120.0,
            "score": score,
            "class_id": 0,
            "confirmed": confirmed,
            "matched": True,
            "contrast": contrast,
            "east_m": east + rng.normal(0, noise, n),
            "north_m": north + rng.normal(0, noise, n),
        }
    )


def _cams(n_frames):
    f = np.arange(n_frames)
    return pd.DataFrame(
        {"east_m": f * 0.5 - 50, "north_m": -20.0, "up_m": 50.0}, index=pd.Index(f, name="frame")
    )


def test_ranking_prefers_persistent_confident_tracks_and_merges_one_place():
    obs = pd.concat(
        [
            _track("a", 1, 0, 120, 10, 10, score=0.9, seed=1),  # long, confident
            _track("a", 2, 200, 40, 10.8, 9.5, score=0.9, seed=2),  # same place, later pass
            _track("a", 3, 20, 15, -30, 5, score=0.4, contrast=8.0, seed=3),  # short, weak
            _track("a", 4, 0, 50, 60, 60, confirmed=False, seed=4),  # never confirmed: not a candidate
        ]
    )
    cams = {"a": _cams(300)}
    times = {"a": np.arange(300) * (NS // FPS)}
    summaries = summarize_tracks(obs, cams, GeolocationParams())
    assert set(summaries["track_id"]) == {1, 2, 3}
    cands = build_candidates(summaries, obs, cams, times, LocalFrame(46.5, 8.0), RankParams())
    assert [c.rank for c in cands] == [1, 2]
    best, weak = cands
    assert set(best.track_ids) == {1, 2}
    assert abs(best.east_m - 10.3) < 0.5 and best.score > weak.score
    assert best.uncertainty_95_m > 0
    # the clip is the longest padded span: track 1, padded by 2 s at the end, clipped at 0 at the start
    assert best.frame_start == 0 and best.frame_end == 119 + 2 * FPS
    assert 46.5 < best.lat_deg < 46.51 and 8.0 < best.lon_deg < 8.01


def test_min_track_duration_and_score_threshold():
    obs = _track("a", 1, 0, 5, 0, 0)  # 0.4 s
    cams = {"a": _cams(10)}
    s = summarize_tracks(obs, cams, GeolocationParams())
    assert (
        build_candidates(s, obs, cams, {"a": np.arange(10) * (NS // FPS)}, LocalFrame(0, 0), RankParams())
        == []
    )


def test_group_by_place_is_single_linkage():
    s = pd.DataFrame({"east_m": [0.0, 5.0, 10.0, 100.0], "north_m": [0.0, 0.0, 0.0, 0.0]})
    labels = group_by_place(s, 6.0)
    assert labels[0] == labels[1] == labels[2] != labels[3]


def test_tracks_seen_together_are_one_place_only_within_the_concurrent_distance():
    s = pd.DataFrame(
        {
            "video": ["a", "a", "a", "b"],
            "east_m": [0.0, 4.5, 1.5, -2.0],
            "north_m": [0.0, 0.0, 0.0, 0.0],
            # 0 and 1 seen together for 8 s; 2 together with 0 for 0.5 s (a hand-over); 3 in another video
            "t_start_ns": [0, 2 * NS, int(9.5 * NS), 0],
            "t_end_ns": [10 * NS, 20 * NS, 30 * NS, 10 * NS],
        }
    )
    assert len(set(group_by_place(s, 6.0))) == 1  # by distance alone: one place
    labels = group_by_place(s, 6.0, concurrent_merge_distance_m=2.0)
    assert labels[0] == labels[2] == labels[3] != labels[1]  # 1 is another object seen beside 0 (and 2, 3)
    labels = group_by_place(s, 6.0, concurrent_merge_distance_m=5.0)
    assert len(set(labels)) == 1  # within the concurrent distance: one place again
    walker_and_rock = group_by_place(s.iloc[:2], 6.0, concurrent_merge_distance_m=0.0)
    assert walker_and_rock[0] != walker_and_rock[1]


def test_the_concurrent_distance_reaches_the_candidates():
    obs = pd.concat([_track("a", 1, 0, 80, 10, 10, seed=1), _track("a", 2, 0, 80, 14.0, 10, seed=2)])
    cams, times = {"a": _cams(100)}, {"a": np.arange(100) * (NS // FPS)}
    summaries = summarize_tracks(obs, cams, GeolocationParams())
    merged = build_candidates(summaries, obs, cams, times, LocalFrame(46.5, 8.0), RankParams())
    apart = build_candidates(
        summaries, obs, cams, times, LocalFrame(46.5, 8.0), RankParams(concurrent_merge_distance_m=2.0)
    )
    assert [len(c.track_ids) for c in merged] == [2] and sorted(len(c.track_ids) for c in apart) == [1, 1]
    assert sorted(round(c.east_m) for c in apart) == [10, 14]


def _mission(scores):
    obs = pd.concat([_track("a", i + 1, 0, 40, 20.0 * i, 0, score=s, seed=i) for i, s in enumerate(scores)])
    cams = {"a": _cams(60)}
    return obs, cams, summarize_tracks(obs, cams, GeolocationParams())


def test_relative_evidence_keeps_faint_persons_of_a_faint_sortie_and_drops_faint_clutter_of_a_clear_one():
    params = RankParams(min_relative_evidence=0.5)
    times = {"a": np.arange(60) * (NS // FPS)}
    # A sortie whose persons are all faint (score ~0.2): all of them stay candidates.
    obs, cams, faint = _mission([0.2, 0.22, 0.18])
    assert len(build_candidates(faint, obs, cams, times, LocalFrame(46.5, 8.0), params)) == 3
    assert faint_tracks(faint, params).empty
    # A sortie with clear persons (0.95) and two much weaker warm objects: the weak ones are left out, and listed.
    obs, cams, clear = _mission([0.95, 0.97, 0.9, 0.3, 0.4])
    cands = build_candidates(clear, obs, cams, times, LocalFrame(46.5, 8.0), params)
    assert sorted(t for c in cands for t in c.track_ids) == [1, 2, 3]
    low = faint_tracks(clear, params)
    assert sorted(low["track_id"]) == [4, 5]
    assert (low["relative_evidence"] < 0.5).all()
    # Off by default: every persistent track is a candidate.
    assert len(build_candidates(clear, obs, cams, times, LocalFrame(46.5, 8.0), RankParams())) == 5
