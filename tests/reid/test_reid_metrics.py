from __future__ import annotations

import numpy as np
import pytest

from analyzer.reid import retrieval_scores


def unit(*angles_deg):
    a = np.radians(angles_deg)
    return np.column_stack([np.cos(a), np.sin(a)])


def test_cmc_and_map_hand_made():
    # Gallery on the unit circle; each query's ranking is fixed by angle.
    gallery = unit(0, 10, 20, 90)
    gallery_ids = np.array([1, 2, 1, 3])
    query = unit(1, 19, 85, 45)
    query_ids = np.array([1, 1, 2, 4])  # identity 4 is not in the gallery -> not scored
    scores = retrieval_scores(query, query_ids, gallery, gallery_ids)
    # q0 (1 deg): ranking 0,10,20,90 -> ids 1,2,1,3: first hit rank 1, AP = (1/1 + 2/3) / 2
    # q1 (19 deg): ranking 20,10,0,90 -> ids 1,2,1,3: first hit rank 1, AP = (1 + 2/3) / 2
    # q2 (85 deg, id 2): ranking 90,20,10,0 -> ids 3,1,2,1: first hit rank 3, AP = 1/3
    assert scores.n_queries == 3
    np.testing.assert_allclose(scores.cmc, [2 / 3, 2 / 3, 1.0, 1.0])
    assert scores.rank1 == pytest.approx(2 / 3)
    assert scores.rank5 == pytest.approx(1.0)
    expected_ap = [(1 + 2 / 3) / 2, (1 + 2 / 3) / 2, 1 / 3]
    assert scores.mean_average_precision == pytest.approx(np.mean(expected_ap))


def test_no_scorable_query():
    scores = retrieval_scores(unit(0), np.array([9]), unit(0, 90), np.array([1, 2]))
    assert scores.n_queries == 0 and np.isnan(scores.mean_average_precision)


def test_ranked_retrieval_with_junk_and_gated_out_entries():
    from analyzer.reid import ranked_retrieval

    inf = np.inf
    gallery_ids = np.array([1, 2, 1, 3])
    distance = np.array(
        [
            [0.1, 0.2, 0.3, 0.05],  # q0 (id 1): entry 0 is junk (itself); ranking ids 3, 2, 1 -> hit at rank 3
            [0.4, inf, 0.1, 0.2],  # q1 (id 2): its one true match is outside the gate -> never retrieved, AP 0
            [0.1, 0.1, 0.1, 0.1],  # q2 (id 3): its one true match is junk -> not scored
        ]
    )
    valid = np.array([[False, True, True, True], [True] * 4, [True, True, True, False]])
    scores = ranked_retrieval(distance, np.array([1, 2, 3]), gallery_ids, valid)
    assert scores.n_queries == 2
    np.testing.assert_allclose(scores.cmc, [0.0, 0.0, 0.5, 0.5])
    assert scores.mean_average_precision == pytest.approx((1 / 3 + 0.0) / 2)


def test_ranked_retrieval_matches_retrieval_scores_without_masks():
    from analyzer.reid import ranked_retrieval

    gallery, query = unit(0, 10, 20, 90), unit(1, 19, 85)
    ids_g, ids_q = np.array([1, 2, 1, 3]), np.array([1, 1, 2])
    a = retrieval_scores(query, ids_q, gallery, ids_g)
    b = ranked_retrieval(1.0 - query @ gallery.T, ids_q, ids_g)
    np.testing.assert_allclose(a.cmc, b.cmc)
    assert a.mean_average_precision == pytest.approx(b.mean_average_precision)
