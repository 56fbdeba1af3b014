"""tools/fit_decisions.py: the ranked-list quality that chose sar-default's rank weights."""

from __future__ import annotations

import math

import pandas as pd
import pytest


@pytest.fixture(scope="module")
def fd(load_tool):
    return load_tool("fit_decisions")


def sortie(ranked_dists: list[list[float]], n_persons: int) -> tuple[pd.DataFrame, int, float]:
    """Candidates in rank order 1..N with their distances (m) to each person in view."""
    cands = pd.DataFrame({"rank": range(1, len(ranked_dists) + 1), "dist": ranked_dists})
    return cands, n_persons, 0.5


def test_average_precision_of_the_order_counts_each_person_once_and_misses_as_zero(fd) -> None:
    # persons A, B, C; ranks: a rock, A, A again (a duplicate: no hit), B; C never found
    one = sortie([[40.0, 50.0, 60.0], [1.0, 30.0, 60.0], [2.0, 30.0, 60.0], [30.0, 4.0, 60.0]], 3)
    # a perfect sortie: its only person first
    two = sortie([[0.5], [20.0]], 1)
    quality = fd.ranked_list_quality([one, two], top=3)
    ap_one = (1 / 2 + 2 / 4) / 3
    assert math.isclose(quality["mean_ap"], round((ap_one + 1.0) / 2, 4))
    assert quality["found_in_top_3"] == 2  # A (rank 2) and the second sortie's person; B is 4th
    assert quality["persons"] == 4


def test_a_better_order_of_the_same_candidates_scores_higher(fd) -> None:
    rows = [[30.0], [30.0], [0.5]]
    worse = fd.ranked_list_quality([sortie(rows, 1)])
    better = fd.ranked_list_quality([sortie(rows[::-1], 1)])
    assert better["mean_ap"] == 1.0 and worse["mean_ap"] == pytest.approx(1 / 3, abs=1e-4)
