"""scikit-learn's outlier-detector methods on `Detector`: score_samples, decision_function,
predict, fit_predict, per sample, in the caller's row order.

They follow sklearn's conventions for novelty detectors (`sklearn.neighbors.LocalOutlierFactor`
with novelty=True, `IsolationForest`), so code written for those reads a `Detector` alike:

- X is a DataFrame in the lake's layout (`run_id`, `t` in seconds, the model's channels; one
  run may come without `run_id`), N rows in any order; every method returns (N,) aligned with
  X's rows (row k of the result is row k of X), however X is sorted.
- `score_samples(X)`: the opposite of the sample score (docs/method.md §5.5: log(p) / log(beta),
  p the predictive tail probability of the sample's Mahalanobis distance), so lower is more
  abnormal, as in sklearn; the sample threshold sits at -1 (`offset_`).
- `decision_function(X) = score_samples(X) - offset_ = 1 - score`: negative for samples beyond
  the sample threshold (anomalous), positive for normal ones, 0 on it.
- `predict(X)`: +1 normal, -1 anomalous, per sample, from the sample's label; and 0 where the
  model cannot judge the sample (label "unknown": outside the model's support, too few training
  runs there, channels missing), for which score_samples and decision_function are NaN.
  sklearn detectors never say 0; a caller that needs two classes decides what unknown means.

The run-level verdict (which sklearn has no method for) stays `Detector.score(df)[1]`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from trajcheck.eval.detect.labels import ANOMALOUS, NORMAL

__all__ = ["OutlierMethods"]

#: The run id given to X's rows when X has no `run_id` column (one run).
_ONE_RUN = "run"


class OutlierMethods:
    """sklearn-shaped per-sample methods, mixed into `Detector` (it supplies `fit`, `score`)."""

    #: sklearn's `offset_`: decision_function = score_samples - offset_; the sample threshold.
    offset_ = -1.0

    def _scored(self, X: pd.DataFrame) -> pd.DataFrame:
        """SCORES samples (score, label) of X's rows, in X's row order."""
        if not isinstance(X, pd.DataFrame):
            raise TypeError(f"X must be a pandas DataFrame in the lake's layout, not {type(X)}")
        frame = X if "run_id" in X.columns else X.assign(run_id=_ONE_RUN)
        if frame["run_id"].isna().any():
            raise ValueError("X has rows without a run_id")
        # score_frame takes runs in order of first appearance, each sorted by t (stable): the
        # same permutation, built here, puts its rows back in X's order.
        t = frame["t"].to_numpy(dtype=np.float64)
        groups = frame.groupby("run_id", sort=False, observed=True).indices.values()
        order = np.concatenate(
            [idx[np.argsort(t[idx], kind="stable")] for idx in groups] or [np.empty(0, np.int64)]
        )
        samples, _ = self.score(frame)  # type: ignore[attr-defined]
        out = pd.DataFrame(index=pd.RangeIndex(len(frame)), columns=["score", "label"])
        out.iloc[order, 0] = samples["score"].to_numpy(dtype=np.float64)
        out.iloc[order, 1] = samples["label"].astype(str).to_numpy()
        return out

    def score_samples(self, X: pd.DataFrame) -> np.ndarray:
        """(N,) minus the sample score: lower = more abnormal, -1 = the sample threshold; NaN
        where the sample is unknown. X: (N rows) the lake's layout."""
        return -self._scored(X)["score"].to_numpy(dtype=np.float64)

    def decision_function(self, X: pd.DataFrame) -> np.ndarray:
        """(N,) score_samples(X) - offset_ = 1 - score: < 0 anomalous, > 0 normal, NaN unknown."""
        return self.score_samples(X) - self.offset_

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        """(N,) int8: +1 normal, -1 anomalous, 0 unknown, per row of X (its sample's label)."""
        label = self._scored(X)["label"].to_numpy()
        return np.select([label == NORMAL, label == ANOMALOUS], [1, -1], 0).astype(np.int8)

    def fit_predict(self, X: pd.DataFrame, y: Any = None, **fit_params: Any) -> np.ndarray:
        """fit(X) then predict(X) (y is ignored, as in sklearn). The training runs' own samples
        are judged by the model they are part of: expect fewer flags than on new runs."""
        self.fit(X, **fit_params)  # type: ignore[attr-defined]
        return self.predict(X)
