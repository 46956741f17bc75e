"""Detection metrics against hand-computed values and their defining relations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajcheck.eval.report.metrics import (
    RankedSamples,
    average_precision,
    bootstrap_runs,
    event_recall,
    in_intervals,
    precision_recall_f1,
    roc_auc,
    summary_quantiles,
    top_k_accuracy,
)

SCORES = np.array([0.1, 0.4, 0.35, 0.8])
LABELS = np.array([False, False, True, True])


def test_roc_auc_matches_the_hand_count_of_ordered_pairs() -> None:
    # Pairs (pos, neg): (0.35, 0.1) right, (0.35, 0.4) wrong, (0.8, *) right: 3 of 4.
    assert roc_auc(SCORES, LABELS) == pytest.approx(0.75)


def test_roc_auc_counts_ties_as_half_and_is_nan_for_one_class() -> None:
    assert roc_auc(np.array([1.0, 1.0]), np.array([True, False])) == pytest.approx(0.5)
    assert roc_auc(np.array([3.0, 1.0, 1.0]), np.array([True, True, False])) == pytest.approx(0.75)
    assert math.isnan(roc_auc(np.array([1.0, 2.0]), np.array([True, True])))


def test_average_precision_is_the_step_sum_of_precision_over_recall() -> None:
    # Ranked: 0.8 (+) P=1 R=.5; 0.4 (-); 0.35 (+) P=2/3 R=1 -> AP = .5*1 + .5*2/3.
    assert average_precision(SCORES, LABELS) == pytest.approx(0.5 + 0.5 * 2 / 3)
    perfect = average_precision(np.array([3.0, 2.0, 1.0]), np.array([True, True, False]))
    assert perfect == pytest.approx(1.0)
    assert math.isnan(average_precision(SCORES, np.zeros(4, dtype=bool)))


def test_weights_equal_repeating_samples(rng: np.random.Generator) -> None:
    scores = rng.normal(size=60).round(1)  # rounding makes ties
    labels = rng.random(60) < 0.3
    counts = rng.integers(0, 4, 60)
    rep_s, rep_l = np.repeat(scores, counts), np.repeat(labels, counts)
    assert roc_auc(scores, labels, counts) == pytest.approx(roc_auc(rep_s, rep_l))
    assert average_precision(scores, labels, counts) == pytest.approx(
        average_precision(rep_s, rep_l)
    )


def test_agrees_with_scikit_learn(rng: np.random.Generator) -> None:
    sk = pytest.importorskip("sklearn.metrics")
    scores = rng.normal(size=500).round(2)
    labels = rng.random(500) < 0.2
    scores[labels] += 0.7
    assert roc_auc(scores, labels) == pytest.approx(sk.roc_auc_score(labels, scores))
    assert average_precision(scores, labels) == pytest.approx(
        sk.average_precision_score(labels, scores)
    )


def test_ranked_samples_reweight_runs_like_repeating_them(rng: np.random.Generator) -> None:
    scores = rng.normal(size=90)
    labels = rng.random(90) < 0.4
    run = np.repeat(np.arange(3), 30)
    ranked = RankedSamples(scores, labels, run)
    counts = np.array([2.0, 0.0, 1.0])
    keep = np.concatenate([np.flatnonzero(run == 0)] * 2 + [np.flatnonzero(run == 2)])
    assert ranked.roc_auc(counts) == pytest.approx(roc_auc(scores[keep], labels[keep]))
    assert ranked.average_precision(counts) == pytest.approx(
        average_precision(scores[keep], labels[keep])
    )


def test_metrics_reject_nan_scores_and_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="NaN"):
        roc_auc(np.array([np.nan, 1.0]), np.array([True, False]))
    with pytest.raises(ValueError, match="1-D of one length"):
        roc_auc(np.array([1.0, 2.0]), np.array([True]))
    with pytest.raises(ValueError, match="weights must have shape"):
        roc_auc(SCORES, LABELS, np.ones(3))
    with pytest.raises(ValueError, match="differ in shape"):
        precision_recall_f1(np.array([True]), np.array([True, False]))
    with pytest.raises(ValueError, match="rankings for"):
        top_k_accuracy([["a"]], ["a", "b"], 1)


def test_precision_recall_f1_counts_every_sample_once() -> None:
    pred = np.array([True, True, False, False, True])
    truth = np.array([True, False, True, False, True])
    p, r, f1 = precision_recall_f1(pred, truth)
    assert (p, r) == pytest.approx((2 / 3, 2 / 3))
    assert f1 == pytest.approx(2 / 3)
    p, r, f1 = precision_recall_f1(np.zeros(3, bool), np.array([True, False, False]))
    assert math.isnan(p)
    assert r == 0.0
    assert math.isnan(f1)


def test_intervals_and_event_recall() -> None:
    t = np.arange(10.0)
    assert in_intervals(t, [(2.0, 3.0), (8.5, 20.0)]).nonzero()[0].tolist() == [2, 3, 9]
    pred = np.zeros(10, bool)
    pred[3] = True
    assert event_recall(t, pred, [(2.0, 3.0), (8.5, 20.0)]) == (1, 2)
    assert event_recall(t, pred, []) == (0, 0)


def test_top_k_accuracy_counts_distinct_joints_of_channels() -> None:
    ranking = [
        ["l_leg_kny.effort", "l_leg_kny.position", "l_leg_hpy.effort"],
        ["r_leg_kny.effort", "l_leg_aky.position", "l_leg_kny.velocity"],
    ]
    truth = ["l_leg_kny", "l_leg_kny"]
    assert top_k_accuracy(ranking, truth, 1) == pytest.approx(0.5)
    assert top_k_accuracy(ranking, truth, 3) == pytest.approx(1.0)
    assert math.isnan(top_k_accuracy([], [], 1))


def test_summary_quantiles_ignore_missing_values() -> None:
    assert summary_quantiles(np.array([1.0, np.nan, 3.0, 2.0]), (0.5,)) == [2.0]
    assert all(math.isnan(v) for v in summary_quantiles(np.array([np.nan])))


def test_bootstrap_interval_brackets_the_estimate_and_is_seeded(
    rng: np.random.Generator,
) -> None:
    values = rng.normal(1.0, 1.0, size=40)

    def mean(counts: np.ndarray) -> float:
        return float((counts * values).sum() / counts.sum())

    est, low, high = bootstrap_runs(mean, 40, n_boot=300, seed=3)
    assert est == pytest.approx(values.mean())
    assert low < est < high
    # The 95 % interval of a mean of 40 unit-variance values is about +-1.96/sqrt(40).
    assert high - low == pytest.approx(2 * 1.96 / np.sqrt(40), rel=0.3)
    assert bootstrap_runs(mean, 40, n_boot=300, seed=3) == (est, low, high)
    assert all(math.isnan(v) for v in bootstrap_runs(mean, 0))
