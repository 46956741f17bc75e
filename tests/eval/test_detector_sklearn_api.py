"""`Detector`'s scikit-learn outlier-detector methods: per sample, in the caller's row order,
with sklearn's signs (lower score_samples = more abnormal, decision_function < 0 = outlier)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scored_inputs import Scored

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.report.scores import read_scores
from trajcheck.ingest import Lake


def test_methods_agree_with_scores_row_by_row_whatever_the_row_order(scored: Scored) -> None:
    det = Detector.load(scored.model, device="cpu")
    lake = Lake(scored.lake)
    ids = [scored.ids["knee.parquet"], scored.ids["heldout.parquet"]]
    X = pd.concat([lake.read_run(r).assign(run_id=r) for r in ids], ignore_index=True)
    shuffled = X.sample(frac=1.0, random_state=3).reset_index(drop=True)
    samples = read_scores(scored.scores).samples.set_index(["run_id", "t"])
    key = list(zip(shuffled["run_id"], shuffled["t"], strict=True))
    expected_score = samples.loc[key, "score"].to_numpy(np.float64)
    expected_label = samples.loc[key, "label"].astype(str).to_numpy()

    s = det.score_samples(shuffled)
    assert s.shape == (len(shuffled),)
    # SCORES keeps scores as float32: equal to that rounding.
    np.testing.assert_allclose(s, -expected_score, rtol=1e-6, equal_nan=True)
    np.testing.assert_allclose(
        det.decision_function(shuffled), 1 - expected_score, rtol=1e-6, atol=1e-7, equal_nan=True
    )
    pred = det.predict(shuffled)
    want = np.select([expected_label == "normal", expected_label == "anomalous"], [1, -1], 0)
    np.testing.assert_array_equal(pred, want)
    # The signs say the same as the labels: outliers below 0, inliers above, unknown NaN.
    d = det.decision_function(shuffled)
    assert (d[pred == -1] < 0).all()
    assert (d[pred == 1] >= 0).all()
    assert np.isnan(d[pred == 0]).all()
    # The faulty run has outliers after the knee fault, the held-out normal run few.
    knee = (shuffled["run_id"] == ids[0]).to_numpy()
    assert (pred[knee & (shuffled["t"] > 1.2).to_numpy()] == -1).mean() > 0.5
    assert (pred[~knee] == -1).mean() < 0.1


def test_one_run_without_run_id_and_the_offset(scored: Scored) -> None:
    det = Detector.load(scored.model, device="cpu")
    run = Lake(scored.lake).read_run(scored.ids["knee.parquet"])
    run = run.drop(columns="run_id", errors="ignore")  # one run: no run_id needed
    assert det.offset_ == -1.0
    np.testing.assert_allclose(
        det.decision_function(run), det.score_samples(run) - det.offset_, equal_nan=True
    )
    with pytest.raises(TypeError, match="pandas DataFrame"):
        det.predict(run.to_numpy())
