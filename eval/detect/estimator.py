"""The detector: fit a behaviour's model from normal runs, score runs against it.

`Detector` is an sklearn-like estimator (keyword-only parameters, `fit` returns self, learned
state ends in `_`). Fitting (paper section III, docs/method.md §2, §4-6):

1. fit the model curve of every channel to all runs at once with registration
   (`trajcheck.model.fit_runs`: per-channel rho, run offsets);
2. store the curve as cubic Hermite pieces on a fine grid, in standardised units;
3. project every training sample onto the curve, group by group, and keep the local residual
   distribution around the curve (per-run cell sums);
4. calibrate the run decision by leave-one-run-out: refit without run r, score r against that
   model and the residual distribution of the other runs about it, and set the thresholds by
   one rule with a stated rate (`calibration.calibrate_runs`: conformal or parametric).

The maths lives in pure modules of `trajcheck.eval.detect` (`curve`, `projection`,
`local_stats`, `calibration`, `alignment`); scoring is `scoring.score_frame`; model files are
`model_file`.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from trajcheck.eval.detect.alignment import register_offset
from trajcheck.eval.detect.calibration import (
    RUN_RULES,
    RunCalibration,
    calibrate_runs,
    run_mean_statistic,
    run_statistic,
)
from trajcheck.eval.detect.curve import GridCurve, curve_grid, sample_curve, standardised_curve
from trajcheck.eval.detect.groups import channel_groups, is_channel
from trajcheck.eval.detect.local_stats import (
    TAIL_KNOTS,
    CellSums,
    LocalStats,
    calibrated_score,
    cell_sums,
    hotelling_quantile,
    local_stats,
    tail_counts,
    tail_table,
)
from trajcheck.eval.detect.projection import project, project_cpu
from trajcheck.eval.detect.scoring import ScoringModel, score_frame, score_run
from trajcheck.eval.detect.sklearn_api import OutlierMethods
from trajcheck.eval.errors import NotFittedError, TrainingDataError
from trajcheck.model.threads import compute_threads

__all__ = ["MIN_TRAINING_RUNS", "Detector", "RunsLike"]

#: Runs as a DataFrame with a `run_id` column, or (run_id, DataFrame) pairs (`Lake.iter_runs`).
RunsLike = pd.DataFrame | Iterable[tuple[str, pd.DataFrame]]

#: Smallest number of training runs: a left-out model of a joint (d = 3 channels) needs
#: n > d + 1 runs for a finite predictive quantile, so R - 1 >= 5.
MIN_TRAINING_RUNS = 6

#: Absolute variance floor of a residual channel (standardised units, squared).
_ABS_FLOOR = 1e-6


class _MappedSpline:
    """A spline read on another time axis: predict(s) = spline.predict((s - b) / a)."""

    def __init__(self, spline: Any, a: float, b: float) -> None:
        self.spline, self.a, self.b = spline, a, b

    def predict(self, s: torch.Tensor, derivative: int = 0) -> torch.Tensor:
        out = self.spline.predict((s - self.b) / self.a, derivative=derivative)
        return torch.as_tensor(out, dtype=torch.float64) / self.a**derivative


class Detector(OutlierMethods):
    """Anomaly detector of one behaviour, fitted on normal runs.

    Besides `score` (SCORES' samples and runs tables), the sklearn outlier-detector methods
    `score_samples`, `decision_function`, `predict`, per sample (`sklearn_api`).

    Parameters (all keyword-only; times in seconds, on the runs' own `t` axis):
      order, rho, knots, max_offset_s, time_scale: passed to `fit_runs` (the model curve);
        knots None (default) = the exact spline on every sample (O(N), docs/method.md §2.9),
        "auto" or an int = binned cells (§2.7). The leave-one-out curves are refits of the
        same kind without the run, on the full fit's registration and rho (§6.2).
      rho_floor: None, or the smallest rho GCV may choose for every channel (on the model
        axis, seconds; e.g. `trajcheck.model.rho_for_bandwidth(0.02, pooled_rate_hz)`), so
        that GCV does not follow a quantised encoder's steps (docs/method.md §2.9); passed
        to `fit_runs`.
      window_s: projection window Delta (absorbs local time shifts).
      time_scale_c: projection scale c, standardised units per second, or "auto" (per group,
        the median speed of the curve, so time and value weigh alike at typical speed).
      n_grid: coarse grid points of the projection window.
      curve_dt: node spacing of the stored curve. stats_dt: cell size of the residual statistics.
      bandwidth_s: half-width of the window of the local residual distribution.
      shrinkage: intensity of shrinking the run-to-run correlations towards 0: "auto"
        (estimated from the data per node, Schafer-Strimmer) or a fixed value in [0, 1].
      floor_fraction: variance floor per channel, as a fraction of its overall residual sd.
      sample_alpha: per-sample tail probability beta of the predictive quantile.
      sample_calibration: "loo" (the sample p-values mapped through the share of the training
        runs' leave-one-out samples that were as extreme, per group) or "model" (the F law
        as it is). docs/method.md §5.5.
      min_runs: least contributing runs for a judgement ("auto" = max(d + 2, ceil(R / 2))).
      false_alarm_rate: share of normal runs the run rule may flag.
      run_rule: "conformal" (rank among the leave-one-out statistics, rate guaranteed
        <= k / (R + 1); needs R >= 1 / rate - 1 runs), "parametric" (log-normal statistics,
        Gaussian copula: rate as stated under that assumption) or "auto" (conformal where R
        allows the rate, else parametric). See `calibration.calibrate_runs`.
      loo_margin: an explicit factor on both run thresholds, 1 (default) = none. Kept for
        recipes and old model files; a value > 1 makes the rule stricter than stated (the
        delivered rate is then below `false_alarm_rate`; the model file records it).
      smooth_s: window of the run statistic. cap: cap of a sample's score inside it.
      min_known_fraction: a run with fewer known samples and no alarm is "unknown".
      device: torch device for fitting and scoring (None = CUDA when available, else CPU).
      fitter: the multi-run spline fit (None = `trajcheck.model.fit_runs`); not saved.
    """

    def __init__(
        self,
        *,
        # the model curve (`trajcheck.model.fit_runs`)
        order: int = 2,
        rho: str | float = "auto",
        rho_floor: float | None = None,
        knots: str | int | None = None,
        max_offset_s: float = 0.6,
        time_scale: bool = False,
        # the normal projection
        window_s: float = 0.3,
        time_scale_c: str | float = "auto",
        n_grid: int = 21,
        curve_dt: float = 0.002,
        # the local residual distribution and the sample score
        stats_dt: float = 0.01,
        bandwidth_s: float = 0.05,
        shrinkage: float | str = "auto",
        floor_fraction: float = 0.1,
        sample_alpha: float = 0.01,
        sample_calibration: str = "loo",
        min_runs: str | int = "auto",
        # the run decision and its calibration
        false_alarm_rate: float = 0.05,
        run_rule: str = "auto",
        loo_margin: float = 1.0,
        smooth_s: float = 0.2,
        cap: float = 10.0,
        min_known_fraction: float = 0.5,
        # not recorded in the model file
        device: str | torch.device | None = None,
        fitter: Callable[..., Any] | None = None,
    ) -> None:
        self.order = order
        self.rho = rho
        self.rho_floor = rho_floor
        self.knots = knots
        self.max_offset_s = max_offset_s
        self.time_scale = time_scale
        self.window_s = window_s
        self.time_scale_c = time_scale_c
        self.n_grid = n_grid
        self.curve_dt = curve_dt
        self.stats_dt = stats_dt
        self.bandwidth_s = bandwidth_s
        self.shrinkage = shrinkage
        self.floor_fraction = floor_fraction
        self.sample_alpha = sample_alpha
        self.sample_calibration = sample_calibration
        self.min_runs = min_runs
        self.false_alarm_rate = false_alarm_rate
        self.run_rule = run_rule
        self.loo_margin = loo_margin
        self.smooth_s = smooth_s
        self.cap = cap
        self.min_known_fraction = min_known_fraction
        self.device = device
        self.fitter = fitter

    # -- parameters ---------------------------------------------------------------------------

    #: Parameters recorded in the model file (everything but the device and the fitter).
    PARAMS = (
        "order",
        "rho",
        "rho_floor",
        "knots",
        "max_offset_s",
        "time_scale",
        "window_s",
        "time_scale_c",
        "n_grid",
        "curve_dt",
        "stats_dt",
        "bandwidth_s",
        "shrinkage",
        "floor_fraction",
        "sample_alpha",
        "sample_calibration",
        "min_runs",
        "false_alarm_rate",
        "run_rule",
        "loo_margin",
        "smooth_s",
        "cap",
        "min_known_fraction",
    )

    def get_params(self) -> dict[str, Any]:
        """The recorded parameters as a dict."""
        return {k: getattr(self, k) for k in self.PARAMS}

    def _device(self) -> torch.device:
        if self.device is not None:
            return torch.device(self.device)
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")

    def _fitter(self) -> Callable[..., Any]:
        if self.fitter is not None:
            return self.fitter
        from trajcheck.model import fit_runs

        return fit_runs

    def _fit_curve(self, runs: Sequence[tuple[np.ndarray, np.ndarray]], rho: Any = None) -> Any:
        # rho_floor only where set: a custom fitter need not know it.
        floor = {} if self.rho_floor is None else {"rho_floor": float(self.rho_floor)}
        return self._fitter()(
            list(runs),
            order=self.order,
            rho=self.rho if rho is None else rho,
            knots=self.knots,
            register=True,
            max_offset_s=self.max_offset_s,
            time_scale=self.time_scale,
            device=self._device(),
            **floor,
        )

    # -- fit ----------------------------------------------------------------------------------

    @compute_threads()
    def fit(
        self,
        runs: RunsLike,
        *,
        channels: Sequence[str] | None = None,
        robot: str | None = None,
        behavior: str | None = None,
        lake_schema_version: int | None = None,
        source: str | None = None,
    ) -> Detector:
        """Fit the model, the residual distribution and the run threshold on normal runs.

        runs: a DataFrame in the lake's layout with `run_id`, `t` (seconds) and channel
          columns, or (run_id, DataFrame) pairs. At least MIN_TRAINING_RUNS (6) runs.
        channels: channels to model (default: every `<joint>.position|velocity|effort` and
          `com.*` column with data). robot, behavior, lake_schema_version, source: recorded in
          the model file and checked when scoring.
        Raises TrainingDataError where the runs cannot make a model.
        """
        frames = _as_runs(runs)
        _check_run_count(len(frames))
        self._check_options()
        chosen = _choose_channels(frames, channels)
        data = [_run_arrays(rid, df, chosen) for rid, df in frames]
        mean, scale = _standardisation(data)
        layout = _group_layout(chosen)
        data = [(t, y[:, layout.perm]) for t, y in data]
        self._record_inputs(
            layout,
            [rid for rid, _ in frames],
            robot=robot,
            behavior=behavior,
            lake_schema_version=lake_schema_version,
            source=source,
        )
        mean_t = torch.as_tensor(mean[layout.perm], dtype=torch.float64)
        scale_t = torch.as_tensor(scale[layout.perm], dtype=torch.float64)
        try:
            model_t = self._fit_model_curve(data, mean_t, scale_t)
            sums, e_cat, w_cat = self._training_residuals(data, model_t)
            self.floor_ = self._floor(e_cat, w_cat)
            del e_cat, w_cat  # every training residual (N, G, d): not needed past the floor
            self.stats_ = self._local_stats(sums, None)
            self._calibrate(data, sums, layout.d)
        finally:
            self.__dict__.pop("_runs_fit", None)  # the multi-run fit is not part of the model
        self.rebuild()
        return self

    def _check_options(self) -> None:
        """TrainingDataError naming the option where a choice of the method is not one."""
        if self.run_rule not in RUN_RULES:
            raise TrainingDataError(
                f"run_rule {self.run_rule!r}: expected one of {', '.join(RUN_RULES)}"
            )
        if self.sample_calibration not in ("loo", "model"):
            raise TrainingDataError(
                f"sample_calibration {self.sample_calibration!r}: expected 'loo' or 'model'"
            )
        if self.shrinkage != "auto" and not (
            isinstance(self.shrinkage, int | float) and 0.0 <= self.shrinkage <= 1.0
        ):
            raise TrainingDataError(
                f"shrinkage {self.shrinkage!r}: expected 'auto' or a number in [0, 1]"
            )
        if not (isinstance(self.loo_margin, int | float) and self.loo_margin >= 1.0):
            raise TrainingDataError(
                f"loo_margin {self.loo_margin!r}: expected a number >= 1 (1 = no margin)"
            )

    def _record_inputs(
        self,
        layout: _GroupLayout,
        run_ids: list[str],
        *,
        robot: str | None,
        behavior: str | None,
        lake_schema_version: int | None,
        source: str | None,
    ) -> None:
        """Fit step 1: record what the model is fitted on (channels in group order, groups, runs,
        provenance) and the least contributing runs `min_runs_`."""
        self.channels_ = layout.order
        self.groups_ = layout.names
        self.columns_, self.mask_ = layout.columns, layout.mask
        self.run_ids_ = run_ids
        self.robot_ = robot
        self.behavior_ = behavior
        self.lake_schema_version_ = lake_schema_version
        self.fitted_on_ = {"source": source, "n_runs": len(run_ids)}
        self.n_runs_ = len(run_ids)
        self.min_runs_ = (
            max(layout.d + 2, math.ceil(self.n_runs_ / 2))
            if self.min_runs == "auto"
            else int(self.min_runs)
        )

    def _fit_model_curve(
        self,
        data: list[tuple[np.ndarray, np.ndarray]],
        mean: torch.Tensor,
        scale: torch.Tensor,
    ) -> list[np.ndarray]:
        """Fit step 2: the multi-run spline fit with registration, stored as a grid curve in
        standardised units, and the projection scale c (docs/method.md §4, §5.1, §5.3).

        data: per run (t (N,) seconds, y (N, C) raw values in group order); mean, scale: (C,).
        Sets rho_, offsets_, scales_, support_, curve_, c_, mean_, scale_. Returns each run's
        registered model time (N,) seconds.
        """
        res = self._fit_curve(data)
        self._runs_fit = res  # the leave-one-out refits reuse its registration and rho
        if hasattr(res, "report"):  # reference, rounds, converged (docs/method.md §4)
            self.fitted_on_["registration"] = res.report()
        edge = getattr(res.spline, "gcv_at_edge_", None)
        if edge is not None:  # GCV ran to the end of its range (or the floor): look at these
            picked = torch.as_tensor(edge).cpu().reshape(-1).nonzero().reshape(-1).tolist()
            self.fitted_on_["gcv_at_edge"] = [self.channels_[i] for i in picked]
        rho_ = getattr(res.spline, "rho_", None)
        self.rho_ = None if rho_ is None else torch.as_tensor(rho_, dtype=torch.float64).cpu()
        offsets = np.asarray(torch.as_tensor(res.offsets_).cpu(), dtype=np.float64)
        scales = np.asarray(torch.as_tensor(res.scales_).cpu(), dtype=np.float64)
        model_t = [scales[r] * t + offsets[r] for r, (t, _) in enumerate(data)]
        lo = float(min(m.min() for m in model_t))
        hi = float(max(m.max() for m in model_t))
        curve = sample_curve(res.spline, lo, hi, self.curve_dt, mean=mean, scale=scale)
        self.c_ = self._projection_scale(
            curve, self.columns_, self.mask_, model_t, data, mean, scale
        )
        self.offsets_ = offsets
        self.scales_ = scales
        self.support_ = (lo, hi)
        self.curve_ = curve
        self.mean_, self.scale_ = mean, scale
        return model_t

    def _training_residuals(
        self, data: list[tuple[np.ndarray, np.ndarray]], model_t: list[np.ndarray]
    ) -> tuple[CellSums, torch.Tensor, torch.Tensor]:
        """Fit step 3: every training sample projected onto the full model, its residual binned
        per run and cell (docs/method.md §5.4).

        Returns (cell sums, residuals e (N_all, G, d) standardised, sample weights (N_all,) =
        each run's median sample spacing in seconds).
        """
        lo, hi = self.support_
        n_cells = max(round((hi - lo) / self.stats_dt) + 1, 2)
        base = self._scoring_model(self.curve_, None)
        s_all, e_all, run_all, w_all = [], [], [], []
        for r, ((t, y), tm) in enumerate(zip(data, model_t, strict=True)):
            s, e = self._project(base, torch.as_tensor(tm), torch.as_tensor(y))
            s_all.append(s.cpu())
            e_all.append(e.cpu())
            run_all.append(torch.full((len(t),), r, dtype=torch.long))
            w_all.append(torch.full((len(t),), _median_dt(t), dtype=torch.float64))
        e_cat = torch.cat(e_all)
        w_cat = torch.cat(w_all)
        sums = cell_sums(
            torch.cat(s_all),
            e_cat,
            torch.cat(run_all),
            w_cat,
            n_runs=len(data),
            s0=lo,
            h=self.stats_dt,
            n_cells=n_cells,
        )
        return sums, e_cat, w_cat

    def _calibrate(self, data: list[tuple[np.ndarray, np.ndarray]], sums: CellSums, d: int) -> None:
        """Fit step 4: the predictive quantile table and the run thresholds from leave-one-run-out
        statistics (docs/method.md §5.5, §6). d: the largest group's size.

        Sets quantile_ (n_runs + 1, d + 1; the Hotelling table of the figures), loo_statistics_
        (R, 2), calibration_ (the rule, its nominal and delivered rate), thresholds_ (2,): the
        window and whole-run thresholds of that one rule, and threshold_ = 1.0 (run statistics
        are reported over their thresholds).
        """
        self.quantile_ = torch.as_tensor(
            hotelling_quantile(
                np.arange(self.n_runs_ + 1)[:, None], np.arange(d + 1)[None, :], self.sample_alpha
            )
        )
        self.loo_statistics_, tail = self._leave_one_out(data, self.offsets_, self.scales_, sums)
        self.stats_ = self.stats_.with_tail(torch.as_tensor(tail))
        self.calibration_: RunCalibration = calibrate_runs(
            self.loo_statistics_,
            self.false_alarm_rate,
            rule=self.run_rule,
            margin=self.loo_margin,
        )
        self.thresholds_ = np.asarray(self.calibration_.thresholds, dtype=np.float64)
        self.threshold_ = 1.0

    def _projection_scale(
        self,
        curve: GridCurve,
        columns: torch.Tensor,
        mask: torch.Tensor,
        model_t: list[np.ndarray],
        data: list[tuple[np.ndarray, np.ndarray]],
        mean: torch.Tensor,
        scale: torch.Tensor,
    ) -> torch.Tensor:
        """c per group (standardised units per second): given, or "auto".

        auto = max(median speed ||r'|| of the group's curve, v75 / delta, 1 / window): at typical
        speed time and value weigh alike, and a shift of one coarse grid step delta costs at
        least the 75th percentile v75 of the group's vertical residual, so in groups where the
        residual is mostly noise (the curve explains little, e.g. a wrist spinning freely) the
        projection stays near-vertical instead of trading time for noise; that also lets most
        samples skip the coarse grid (see `projection.project`).
        """
        G = columns.shape[0]
        if self.time_scale_c != "auto":
            return torch.full((G,), float(self.time_scale_c), dtype=torch.float64)
        m = mask[None].to(torch.float64)
        speed = (curve.slope[:, columns] * m).pow(2).sum(-1).sqrt().median(dim=0).values
        K = curve.value.shape[0]
        vert = []
        for tm, (_, y) in zip(model_t, data, strict=True):
            pick = np.linspace(0, len(tm) - 1, min(len(tm), 2000)).round().astype(int)
            idx = torch.as_tensor(np.round((tm[pick] - curve.s0) / curve.h)).clamp(0, K - 1).long()
            z = (torch.as_tensor(y[pick]) - mean) / scale
            diff = (curve.value[idx][:, columns] - z[:, columns]) * m
            vert.append(torch.nan_to_num(diff, nan=0.0).pow(2).sum(-1))
        v75 = torch.quantile(torch.cat(vert), 0.75, dim=0).sqrt()
        delta = 2.0 * self.window_s / max(self.n_grid - 1, 1)
        return torch.maximum(torch.maximum(speed, v75 / delta), torch.tensor(1.0 / self.window_s))

    def _floor(self, e: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """(G, d) variance floor: floor_fraction^2 of each channel's overall residual variance."""
        present = ~torch.isnan(e)
        ww = w[:, None, None] * present
        e0 = torch.where(present, e, torch.zeros_like(e))
        tot = ww.sum(0).clamp(min=1e-300)
        m = (ww * e0).sum(0) / tot
        var = (ww * e0 * e0).sum(0) / tot - m * m
        return (self.floor_fraction**2 * var.clamp(min=0.0)).clamp(min=_ABS_FLOOR)

    def _local_stats(
        self, sums: CellSums, exclude: int | None, shift: torch.Tensor | None = None
    ) -> LocalStats:
        return local_stats(
            sums,
            bandwidth_s=self.bandwidth_s,
            shrinkage=self.shrinkage,
            floor=self.floor_,
            exclude=exclude,
            shift=shift,
        )

    def _curve_shift(self, curve: GridCurve, sums: CellSums) -> torch.Tensor:
        """(K, G, d) full curve minus `curve` at the statistics nodes, per group member.

        A training residual about the full curve plus this is its residual about `curve`
        (same projected time; docs/method.md §6.2), so the other runs' statistics can be taken
        about a leave-one-out curve without projecting them again.
        """
        K = sums.e1.shape[1]
        s = torch.as_tensor(sums.s0 + sums.h * np.arange(K), dtype=torch.float64)
        full = self.curve_.to("cpu").evaluate(s)[0]
        other = curve.to("cpu").evaluate(s)[0]
        delta = (full - other)[:, self.columns_.cpu()]  # (K, G, d)
        return torch.where(self.mask_.cpu()[None], delta, torch.zeros_like(delta))

    def _project(
        self, model: ScoringModel, tm: torch.Tensor, y: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        dev = model.mean.device
        z = (y.to(dev) - model.mean) / model.scale
        # On the CPU the compiled loops (one pass, no whole-run temporaries); else torch.
        how = project_cpu if dev.type == "cpu" else project
        return how(
            model.grouped,
            tm.to(dev),
            z,
            columns=model.columns,
            c=model.c,
            window_s=model.window_s,
            support=model.support,
            n_grid=model.n_grid,
        )

    def _loo_model(
        self,
        r: int,
        data: list[tuple[np.ndarray, np.ndarray]],
        offsets: np.ndarray,
        scales: np.ndarray,
        sums: CellSums,
    ) -> ScoringModel:
        """The scoring model without run r (docs/method.md §6.2): the curve refitted on the
        other runs, mapped onto the full model's time axis, and the other runs' residual
        statistics alone (their cell sums), taken about that curve (`_curve_shift`)."""
        lo, hi = self.support_
        full = getattr(self, "_runs_fit", None)
        if hasattr(full, "curve_without"):
            # Exact for the other runs, on the full model's time axis: their registration and
            # the per-channel rho are the full fit's (`RunsFit.curve_without`, §2.9), read
            # straight on the curve's nodes.
            grid = curve_grid(lo, hi, self.curve_dt)
            value, slope = full.curve_without(data, r, grid)
            curve = standardised_curve(
                lo, self.curve_dt, value, slope, mean=self.mean_, scale=self.scale_
            )
        else:  # a custom fitter: refit with its own registration, mapped onto this axis
            spline = self._mapped_refit(r, data, offsets, scales)
            curve = sample_curve(spline, lo, hi, self.curve_dt, mean=self.mean_, scale=self.scale_)
        stats = self._local_stats(sums, r, self._curve_shift(curve, sums))
        return self._scoring_model(curve, stats)

    def _mapped_refit(
        self,
        r: int,
        data: list[tuple[np.ndarray, np.ndarray]],
        offsets: np.ndarray,
        scales: np.ndarray,
    ) -> _MappedSpline:
        """The curve without run r from the fitter (registration and all) at the full fit's
        rho, mapped onto the full model's time axis by the other runs' registrations."""
        keep = [j for j in range(len(data)) if j != r]
        res = self._fit_curve([data[j] for j in keep], rho=self.rho_)
        off_l = np.asarray(torch.as_tensor(res.offsets_).cpu(), dtype=np.float64)
        sc_l = np.asarray(torch.as_tensor(res.scales_).cpu(), dtype=np.float64)
        a = float(np.mean(scales[keep] / sc_l))  # full = a * loo + b
        b = float(np.mean(offsets[keep] - a * off_l))
        return _MappedSpline(res.spline, a, b)

    def _leave_one_out(
        self,
        data: list[tuple[np.ndarray, np.ndarray]],
        offsets: np.ndarray,
        scales: np.ndarray,
        sums: CellSums,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(R, 2) run statistics (window, whole-run) of each run scored without it, and the
        (G, J) sample tail table of all runs' leave-one-out scores (docs/method.md §5.5, §6.2).

        With sample_calibration "loo", run r's sample scores go through the tail table of the
        other runs' leave-one-out scores before its run statistics are taken (the same step a
        new run takes through the table of all R); with "model" the table is the identity.
        """
        scored = []
        for r, (t, y) in enumerate(data):
            model = self._loo_model(r, data, offsets, scales, sums)
            rs = score_run(model, torch.tensor(t).to(model.mean.device), torch.tensor(y))
            scored.append(rs.group_score)
        counts = [tail_counts(sc, self.sample_alpha) for sc in scored]
        total_c = sum(c for c, _ in counts)
        total_n = sum(n for _, n in counts)
        loo = self.sample_calibration == "loo"
        out = np.empty((len(data), 2))
        for r, ((t, _), sc) in enumerate(zip(data, scored, strict=True)):
            if loo:
                table = tail_table(total_c - counts[r][0], total_n - counts[r][1])
                sc = calibrated_score(sc, table, self.sample_alpha)
            window = run_statistic(t, sc, window_s=self.smooth_s, cap=self.cap).value
            out[r] = window, run_mean_statistic(sc, cap=self.cap)[0]
        G = scored[0].shape[1]
        ident = np.log(np.tile(TAIL_KNOTS, (G, 1)))
        return out, tail_table(total_c, total_n) if loo else ident

    def _scoring_model(self, curve: GridCurve, stats: LocalStats | None) -> ScoringModel:
        dev = self._device()
        reg = [
            i for i, ch in enumerate(self.channels_) if not ch.endswith((".velocity", ".effort"))
        ]
        reg = [i for i in reg if not self.channels_[i].startswith("com.v")]
        model = ScoringModel(
            curve=curve,
            stats=stats,
            columns=self.columns_,
            mask=self.mask_,
            c=self.c_,
            mean=self.mean_,
            scale=self.scale_,
            register_columns=torch.as_tensor(reg or list(range(len(self.channels_)))),
            quantile=getattr(self, "quantile_", torch.zeros(1, 1, dtype=torch.float64)),
            support=self.support_,
            window_s=self.window_s,
            n_grid=self.n_grid,
            max_offset_s=self.max_offset_s,
            min_runs=self.min_runs_,
            smooth_s=self.smooth_s,
            cap=self.cap,
            beta=self.sample_alpha,
        )
        return model.to(dev)

    def rebuild(self) -> None:
        """Build the scoring model and the content hash `hash_` from the fitted state.

        Called by `fit` and by `model_file.load`, and by whoever changes the recorded state
        after a fit (e.g. `engines.local.fit_lake` records the lake selection in `fitted_on_`),
        so that the hash covers what the model file will hold.
        """
        self.scoring_model_ = self._scoring_model(self.curve_, self.stats_)
        from trajcheck.eval.detect.model_file import to_bytes

        self.hash_ = hashlib.sha256(to_bytes(self)).hexdigest()

    def check_fitted(self) -> Detector:
        """This detector, or NotFittedError where it was neither fitted nor loaded."""
        if not hasattr(self, "scoring_model_"):
            raise NotFittedError(
                "this Detector is not fitted yet: call fit(runs) or Detector.load(path) first"
            )
        return self

    # -- use ----------------------------------------------------------------------------------

    def score(self, df: pd.DataFrame, *, top: int = 3) -> tuple[pd.DataFrame, pd.DataFrame]:
        """Score runs in the lake's layout; see `scoring.score_frame` for the two DataFrames."""
        return score_frame(self, df, top=top)

    def save(self, path: str | Path) -> Path:
        """Write the model file (safetensors tensors + JSON header) atomically; returns path."""
        from trajcheck.eval.detect.model_file import save

        return save(self.check_fitted(), Path(path))

    @classmethod
    def load(cls, path: str | Path, *, device: str | torch.device | None = None) -> Detector:
        """Read a model file written by `save` (no pickle); raises DetectorFileError."""
        from trajcheck.eval.detect.model_file import load

        return load(Path(path), device=device)

    def register(self, t: np.ndarray, y: np.ndarray) -> float:
        """Offset (seconds) of a run against the model: model time = t + offset.

        t: (N,) seconds, sorted; y: (N, C) raw values of `channels_` (NaN = missing).
        """
        m = self.check_fitted().scoring_model_
        tt = torch.as_tensor(np.asarray(t, dtype=np.float64), device=m.mean.device)
        z = torch.as_tensor(np.asarray(y, dtype=np.float64), device=m.mean.device) - m.mean
        z = z / m.scale
        return register_offset(
            m.register_curve,
            tt,
            z[:, m.register_columns],
            max_offset_s=m.max_offset_s,
            support=m.support,
        )


def _as_runs(runs: RunsLike) -> list[tuple[str, pd.DataFrame]]:
    if isinstance(runs, pd.DataFrame):
        if "run_id" not in runs.columns:
            raise TrainingDataError("the runs DataFrame has no run_id column")
        return [(str(k), g) for k, g in runs.groupby("run_id", sort=False, observed=True)]
    return [(str(k), g) for k, g in runs]


def _check_run_count(n_runs: int) -> None:
    """TrainingDataError unless there are MIN_TRAINING_RUNS runs."""
    if n_runs < MIN_TRAINING_RUNS:
        raise TrainingDataError(
            f"fit needs at least {MIN_TRAINING_RUNS} runs (leave-one-run-out calibration "
            f"with 3 channels per joint), got {n_runs}"
        )


def _standardisation(data: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """(C,) mean and (C,) scale of each channel over every sample of every run (raw units).

    A constant channel (a joint that never moves) keeps raw units (scale 1): nothing to scale.
    """
    pooled = np.concatenate([y for _, y in data])
    mean = np.nanmean(pooled, axis=0)
    sd = np.nanstd(pooled, axis=0)
    return mean, np.where(sd > 1e-9 * np.maximum(1.0, np.abs(mean)), sd, 1.0)


@dataclass(frozen=True)
class _GroupLayout:
    """The channels in group order (docs/method.md §5.2).

    order: channel names, group by group; names: (G,) group names; perm: index into the chosen
    channels of each channel in `order`; columns, mask: (G, d) index into `order` of each group
    member, True where real; d: the largest group's size.
    """

    order: list[str]
    names: list[str]
    perm: list[int]
    columns: torch.Tensor
    mask: torch.Tensor
    d: int


def _group_layout(chosen: list[str]) -> _GroupLayout:
    """The group layout of the chosen channels (`groups.channel_groups`)."""
    groups = channel_groups(chosen)
    order = [c for _, members in groups for c in members]
    index = {c: i for i, c in enumerate(order)}
    d = max(len(m) for _, m in groups)
    columns = torch.zeros(len(groups), d, dtype=torch.long)
    mask = torch.zeros(len(groups), d, dtype=torch.bool)
    for g, (_, members) in enumerate(groups):
        for k, ch in enumerate(members):
            columns[g, k], mask[g, k] = index[ch], True
    return _GroupLayout(
        order=order,
        names=[g for g, _ in groups],
        perm=[chosen.index(c) for c in order],
        columns=columns,
        mask=mask,
        d=d,
    )


def _choose_channels(
    frames: list[tuple[str, pd.DataFrame]], channels: Sequence[str] | None
) -> list[str]:
    if channels is None:
        seen: dict[str, None] = {}
        for _, df in frames:
            for col in df.columns:
                if is_channel(col):
                    seen.setdefault(col, None)
        wanted = list(seen)
    else:
        wanted = list(channels)
    for rid, df in frames:
        lacking = [c for c in wanted if c not in df.columns]
        if "t" not in df.columns:
            raise TrainingDataError(f"run {rid!r} has no t column (seconds)")
        if lacking and channels is not None:
            raise TrainingDataError(f"run {rid!r} lacks channel(s) {', '.join(lacking[:5])}")
    with_data = [
        c for c in wanted if any(c in df.columns and df[c].notna().any() for _, df in frames)
    ]
    if not with_data:
        raise TrainingDataError(
            "the training runs have no channel columns with data "
            "(expected <joint>.position|velocity|effort or com.* columns)"
        )
    return with_data


def _run_arrays(rid: str, df: pd.DataFrame, channels: list[str]) -> tuple[np.ndarray, np.ndarray]:
    df = df.sort_values("t", kind="stable")
    t = df["t"].to_numpy(dtype=np.float64)
    if len(t) < 2 or not np.isfinite(t).all():
        raise TrainingDataError(f"run {rid!r} has {len(t)} samples or non-finite t; need >= 2")
    y = np.full((len(t), len(channels)), np.nan)
    for i, c in enumerate(channels):
        if c in df.columns:
            y[:, i] = df[c].to_numpy(dtype=np.float64, na_value=np.nan)
    return t, y


def _median_dt(t: np.ndarray) -> float:
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(np.median(dt)) if dt.size else 1.0
