"""Sortie evaluation: a person no candidate found, but whose track was demoted, is reported as listed in others."""

from __future__ import annotations

import pandas as pd

from analyzer.evaluation.sortie import candidate_metrics, listed_in_others

PERSONS = pd.DataFrame(
    {
        "person_id": [1, 2, 3],
        "posture": ["lying", "standing", "sitting"],
        "lat_deg": [46.5, 46.5005, 46.501],
        "lon_deg": [8.0, 8.0, 8.0],
    }
)


def _places(rows: list[tuple[float, float]], **extra: list) -> pd.DataFrame:
    return pd.DataFrame(
        {"lat_deg": [r[0] for r in rows], "lon_deg": [r[1] for r in rows], "t_start_s": 0.0, "t_end_s": 5.0, **extra}
    )


def test_missed_person_near_a_demoted_track_is_listed_as_its_label() -> None:
    candidates = _places([(46.50001, 8.0)], rank=[1])  # person 1 found (~1 m)
    others = _places(
        [(46.50052, 8.0), (46.5011, 8.0), (46.6, 8.0)],  # ~2 m from person 2, ~11 m from person 3, far
        label=["faint", "animal", "faint"],
    )
    per_person, _, _ = candidate_metrics(candidates, PERSONS, 10.0, 1.0)
    listed_in_others(per_person, others, PERSONS, 10.0)
    assert [p["found"] for p in per_person] == [True, False, False]
    assert [p["listed_as"] for p in per_person] == [None, "faint", None]  # found ones are never "listed"


def test_no_others_file_lists_nothing() -> None:
    per_person, _, _ = candidate_metrics(_places([], rank=[]), PERSONS, 10.0, 1.0)
    listed_in_others(per_person, pd.DataFrame(), PERSONS, 10.0)
    assert [p["listed_as"] for p in per_person] == [None, None, None]
