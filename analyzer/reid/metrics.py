"""Re-identification metrics: CMC and mAP over query/gallery descriptors, and track fragmentation.

Distances are cosine distances of L2-normalised descriptors (``1 - q . g``); ties keep gallery order.
A query whose identity has no gallery entry is not scored (the usual Market-1501 protocol); callers that
put one track's own samples in both sets should split them first. :func:`ranked_retrieval` scores any
``(Q, G)`` distance matrix: a per-query ``valid`` mask drops gallery entries a query may not be matched with
(Market-1501's same-camera junk), and an infinite distance means "never retrieved" (outside a matcher's gate):
such an entry is no hit at any rank, and a true match left out that way lowers the query's average precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True, slots=True)
class RetrievalScores:
    """``cmc[k-1]``: fraction of scored queries whose first correct match is within the top k."""

    cmc: np.ndarray
    mean_average_precision: float
    n_queries: int

    @property
    def rank1(self) -> float:
        return float(self.cmc[0]) if len(self.cmc) else float("nan")

    @property
    def rank5(self) -> float:
        return float(self.cmc[min(4, len(self.cmc) - 1)]) if len(self.cmc) else float("nan")


def retrieval_scores(
    query: np.ndarray, query_ids: np.ndarray, gallery: np.ndarray, gallery_ids: np.ndarray
) -> RetrievalScores:
    """CMC curve (length = gallery size) and mAP for ``query (Q, D)`` against ``gallery (G, D)``."""
    query = np.asarray(query, np.float64).reshape(len(query_ids), -1)
    gallery = np.asarray(gallery, np.float64).reshape(len(gallery_ids), -1)
    return ranked_retrieval(1.0 - query @ gallery.T, query_ids, gallery_ids)


def ranked_retrieval(
    distance: np.ndarray, query_ids: np.ndarray, gallery_ids: np.ndarray, valid: np.ndarray | None = None
) -> RetrievalScores:
    """CMC and mAP from a ``(Q, G)`` distance matrix (``+inf``: not retrieved); ``valid (Q, G)`` bool: the
    gallery entries each query is ranked against (None: all)."""
    query_ids = np.asarray(query_ids)
    gallery_ids = np.asarray(gallery_ids)
    n_gallery = len(gallery_ids)
    if len(query_ids) == 0 or n_gallery == 0:
        return RetrievalScores(np.zeros(n_gallery), float("nan"), 0)
    distance = np.asarray(distance, np.float64).reshape(len(query_ids), n_gallery)
    valid = np.ones(distance.shape, bool) if valid is None else np.asarray(valid, bool)
    relevant = valid & (gallery_ids[None, :] == query_ids[:, None])
    scored = relevant.any(axis=1)
    if not scored.any():
        return RetrievalScores(np.zeros(n_gallery), float("nan"), 0)
    distance, valid, relevant = distance[scored], valid[scored], relevant[scored]
    # Invalid entries and those outside the gate go last, so they never push a retrieved entry down.
    retrieved = valid & np.isfinite(distance)
    order = np.argsort(np.where(retrieved, distance, np.inf), axis=1, kind="stable")
    hit = np.take_along_axis(relevant & retrieved, order, axis=1)  # (Q', G) in rank order
    first_hit = np.where(hit.any(axis=1), hit.argmax(axis=1), n_gallery)
    cmc = (first_hit[:, None] <= np.arange(n_gallery)[None, :]).mean(axis=0)
    precision_at_hit = np.where(hit, np.cumsum(hit, axis=1) / np.arange(1, n_gallery + 1)[None, :], 0.0)
    average_precision = precision_at_hit.sum(axis=1) / relevant.sum(axis=1)
    return RetrievalScores(cmc, float(average_precision.mean()), int(scored.sum()))


@dataclass(frozen=True, slots=True)
class Fragmentation:
    """Track fragmentation against true identities.

    ``ids_per_identity_*``: mean number of distinct track ids (before) / person ids (after) per true identity
    (1.0 is perfect). ``identities_per_person``: mean number of true identities per person id (1.0 means no
    wrong merge); ``wrong_merges``: person ids holding more than one true identity.
    """

    n_identities: int
    ids_per_identity_before: float
    ids_per_identity_after: float
    identities_per_person: float
    wrong_merges: int
    per_identity: pd.DataFrame


def fragmentation(truth: pd.DataFrame, person_ids: pd.DataFrame | None = None) -> Fragmentation:
    """``truth``: rows video, track_id, truth_id (tracks without a true identity left out);
    ``person_ids``: the output of :func:`analyzer.reid.relink` (None: each track is its own person)."""
    table = truth[["video", "track_id", "truth_id"]].drop_duplicates(["video", "track_id"])
    if person_ids is None:
        table = table.assign(
            person_id=pd.factorize(pd.MultiIndex.from_frame(table[["video", "track_id"]]))[0]
        )
    else:
        table = table.merge(
            person_ids[["video", "track_id", "person_id"]], on=["video", "track_id"], how="left"
        )
        missing = table["person_id"].isna()
        # Tracks the relink did not see count as persons of their own.
        table.loc[missing, "person_id"] = -1 - np.arange(int(missing.sum()))
    per_identity = table.groupby("truth_id").agg(
        tracks=("track_id", "size"), persons=("person_id", "nunique")
    )
    per_person = table.groupby("person_id")["truth_id"].nunique()
    if len(table) == 0:
        return Fragmentation(0, float("nan"), float("nan"), float("nan"), 0, per_identity)
    return Fragmentation(
        n_identities=len(per_identity),
        ids_per_identity_before=float(per_identity["tracks"].mean()),
        ids_per_identity_after=float(per_identity["persons"].mean()),
        identities_per_person=float(per_person.mean()),
        wrong_merges=int((per_person > 1).sum()),
        per_identity=per_identity.reset_index(),
    )
