"""trajcheck against the baselines on the same runs, with the same metrics and thresholds.

`compare_scores` evaluates SCORES-layout results of several methods with the report's metrics
(`trajcheck.eval.report.render.summarize`); `run_baseline` fits a baseline on the training runs of a
lake and scores the test runs; `dose_response` finds, per method and fault kind, the smallest
fault level detected in a given share of runs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from trajcheck.core.files import atomic_write
from trajcheck.core.parquet import WRITE_OPTIONS
from trajcheck.eval.baselines.calibrated import CALIBRATION_PARAMS, CalibratedBaseline, run_arrays
from trajcheck.eval.engines.scores import META_FILE, RUNS_FILE, SAMPLES_DIR, write_meta
from trajcheck.eval.report.metrics import RunTruth

__all__ = [
    "CALIBRATION_PARAMS",
    "COMPARISON_COLUMNS",
    "compare_scores",
    "comparison_markdown",
    "dose_response",
    "dose_response_markdown",
    "run_baseline",
    "write_frame",
    "write_scores",
]

#: (metric key, column title, format) of the comparison table.
COMPARISON_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("run_roc_auc", "run ROC AUC", "{:.3f}"),
    ("detection_rate", "detection", "{:.0%}"),
    ("false_alarm_rate", "false alarms", "{:.0%}"),
    ("sample_pr_auc", "sample PR AUC", "{:.3f}"),
    ("sample_f1", "sample F1", "{:.3f}"),
    ("event_recall", "event recall", "{:.0%}"),
    ("time_to_detection_median_s", "TTD median (s)", "{:.2f}"),
    ("top1_attribution", "top-1 joint", "{:.0%}"),
)


def run_baseline(
    method: str,
    train_lake: Any,
    train_ids: Sequence[str],
    test_lake: Any,
    test_ids: Sequence[str],
    channels: Sequence[str],
    *,
    detector_params: Mapping[str, Any] | None = None,
    rate_hz: float = 25.0,
    params: Mapping[str, Any] | None = None,
) -> tuple[CalibratedBaseline, pd.DataFrame, pd.DataFrame]:
    """Fit `method` on training runs of one lake, score test runs of another (they may be the
    same lake): (fitted baseline, samples, runs) in the SCORES layout.

    detector_params: the trajcheck detector's parameters; those in CALIBRATION_PARAMS are
    passed on, so the baseline's thresholds are set by the same rule at the same rates.
    """
    calib = {k: v for k, v in (detector_params or {}).items() if k in CALIBRATION_PARAMS}
    base = CalibratedBaseline(method=method, params=dict(params or {}), rate_hz=rate_hz, **calib)
    base.fit(
        run_arrays(train_lake.iter_runs(list(train_ids), columns=channels), channels), channels
    )
    samples, runs = base.score(
        run_arrays(test_lake.iter_runs(list(test_ids), columns=channels), channels)
    )
    return base, samples, runs


def write_scores(path: str | Path, samples: pd.DataFrame, runs: pd.DataFrame, **meta: Any) -> Path:
    """Write frames as a SCORES folder (so `trajcheck report` reads a baseline's results).

    samples / runs: the SCORES tables (`CalibratedBaseline.score`); meta: SCORES/meta.json's
    fields (strings, numbers, paths). Each file is replaced atomically (`engines.scores`), and
    meta.json, the record of what the folder holds, is removed first and written last, so a
    crash half way never leaves a record over tables it does not describe.
    """
    path = Path(path)
    (path / META_FILE).unlink(missing_ok=True)
    (path / SAMPLES_DIR).mkdir(parents=True, exist_ok=True)
    for old in (path / SAMPLES_DIR).glob("*.parquet"):
        old.unlink()
    write_frame(samples, path / SAMPLES_DIR / "part-0.parquet")
    write_frame(runs, path / RUNS_FILE)
    write_meta(path, meta)
    return path


def write_frame(frame: pd.DataFrame, path: Path) -> Path:
    """Write `frame` as the Parquet file `path` (no index), atomically (`core.files`), with
    page checksums (`core.parquet.WRITE_OPTIONS`)."""
    return atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False, **WRITE_OPTIONS))


def compare_scores(
    results: Mapping[str, Any],
    truth: Mapping[str, RunTruth],
    scenarios: Mapping[str, str],
    *,
    exclude: Sequence[str] = (),
    n_boot: int = 200,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Report summaries per method; results: method -> `trajcheck.eval.report.render.Scores`."""
    from trajcheck.eval.report import summarize

    return {
        name: summarize(scores, truth, scenarios, exclude=exclude, n_boot=n_boot, seed=seed)
        for name, scores in results.items()
    }


def _cell(metric: Mapping[str, Any] | None, fmt: str) -> str:
    if not metric or metric.get("value") is None:
        return "n/a"
    value = fmt.format(metric["value"])
    lo, hi = metric["ci"]
    if lo is None:
        return value
    return f"{value} [{fmt.format(lo)}, {fmt.format(hi)}]"


def comparison_markdown(summaries: Mapping[str, Mapping[str, Any]]) -> str:
    """The comparison as a Markdown table, one row per method (values with 95 % intervals)."""
    head = ["method", *(title for _, title, _ in COMPARISON_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, summary in summaries.items():
        metrics = summary.get("metrics") or {}
        cells = [_cell(metrics.get(key), fmt) for key, _, fmt in COMPARISON_COLUMNS]
        lines.append("| " + " | ".join([name, *cells]) + " |")
    return "\n".join(lines) + "\n"


def dose_response(
    verdicts: Mapping[str, pd.DataFrame],
    levels: Mapping[str, Mapping[str, float]],
    *,
    detect_share: float = 0.9,
) -> pd.DataFrame:
    """Detection share per method, fault kind and level, and the smallest level detected.

    verdicts: method -> runs frame (run_id, verdict); levels: fault kind -> {run_id: level}.
    Returns one row per (method, kind, level): share of runs flagged anomalous, runs, and
    `detected` = share >= detect_share; plus `smallest` per (method, kind) (NaN = none).
    """
    rows = []
    for method, runs in verdicts.items():
        flagged = dict(zip(runs["run_id"], runs["verdict"] == "anomalous", strict=True))
        for kind, by_run in levels.items():
            per_level: dict[float, list[bool]] = {}
            for run_id, level in by_run.items():
                if run_id in flagged:
                    per_level.setdefault(level, []).append(bool(flagged[run_id]))
            for level in sorted(per_level):
                hits = per_level[level]
                share = float(np.mean(hits))
                rows.append(
                    {
                        "method": method,
                        "kind": kind,
                        "level": level,
                        "runs": len(hits),
                        "share": share,
                        "detected": share >= detect_share - 1e-12,
                    }
                )
    table = pd.DataFrame(rows, columns=["method", "kind", "level", "runs", "share", "detected"])
    if table.empty:
        table["smallest"] = []
        return table
    # The smallest level from which every larger level is also detected (a monotone reading:
    # one lucky low level followed by misses is not a detection limit).
    smallest = {}
    for (method, kind), g in table.groupby(["method", "kind"], sort=False):
        g = g.sort_values("level")
        ok = g["detected"].to_numpy()
        tail = np.flatnonzero(~ok)
        start = 0 if tail.size == 0 else tail[-1] + 1
        smallest[(method, kind)] = float(g["level"].iloc[start]) if start < len(g) else np.nan
    table["smallest"] = [
        smallest[(m, k)] for m, k in zip(table["method"], table["kind"], strict=True)
    ]
    return table


def dose_response_markdown(table: pd.DataFrame, detect_share: float) -> str:
    """Markdown: per method and fault kind, the share detected at each level and the limit."""
    if table.empty:
        return "No dose-response runs.\n"
    out = []
    for kind, g in table.groupby("kind", sort=False):
        levels = sorted(g["level"].unique())
        head = ["method", *(f"{x:g}" for x in levels), f"smallest detected in {detect_share:.0%}"]
        out += [f"**{kind}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for method, m in g.groupby("method", sort=False):
            share = dict(zip(m["level"], m["share"], strict=True))
            cells = [f"{share[x]:.0%}" if x in share else "" for x in levels]
            limit = m["smallest"].iloc[0]
            out.append(
                "| "
                + " | ".join([method, *cells, "none" if np.isnan(limit) else f"{limit:g}"])
                + " |"
            )
        out.append("")
    return "\n".join(out)
