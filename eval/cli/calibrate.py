"""`trajcheck calibrate`: measure the false-alarm rates a detector delivers on your own lake.

Fit on R normal runs, score the other normal runs, count: per joint group, the share of known
samples beyond the sample threshold at each alpha (against the nominal alpha), and the share of
held-out runs flagged (against the stated run rate, with a Clopper-Pearson interval), for each R
and several random training sets (docs/method.md §6.5). Every held-out run is normal by the
selection, so every flag is a false alarm.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer

from trajcheck.eval.cli.detect import DeviceOption, WhereOption, parse_where
from trajcheck.eval.cli.support import user_errors

if TYPE_CHECKING:
    from trajcheck.ingest import Lake

__all__ = [
    "FitResult",
    "calibrate",
    "calibration_study",
    "format_study",
    "register",
    "split_runs",
    "summarize_study",
]


@dataclass
class FitResult:
    """One training set of a calibration study and what its held-out normal runs gave.

    n_train: R. seed: the split's seed. train, test: run ids. calibration: the fitted rule
    (`RunCalibration.as_dict`). flagged: held-out runs flagged anomalous. groups: group names.
    exceed: (A, G) known (sample, group) pairs with p < alpha, per alpha. known: (G,) known pairs.
    """

    n_train: int
    seed: int
    train: list[str]
    test: list[str]
    calibration: dict[str, Any]
    flagged: int
    groups: list[str]
    exceed: np.ndarray
    known: np.ndarray
    statistics: list[float] = field(default_factory=list)


def split_runs(run_ids: Sequence[str], n_train: int, seed: int) -> tuple[list[str], list[str]]:
    """A random training set of n_train runs (numpy seed `seed`) and the rest, held out."""
    order = np.random.default_rng(seed).permutation(len(run_ids))
    ids = [run_ids[i] for i in order]
    return sorted(ids[:n_train]), sorted(ids[n_train:])


def _fit_and_score(
    lake: Lake,
    train: list[str],
    test: list[str],
    alphas: Sequence[float],
    params: Mapping[str, Any],
) -> tuple[Any, int, np.ndarray, np.ndarray, list[float]]:
    """Fit on `train`, score `test`: (detector, flagged, exceed (A, G), known (G,), statistics)."""
    from trajcheck.eval.detect.calibration import exceedances
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.detect.groups import is_channel

    channels = [c for c in lake.channels(train) if is_channel(c)]
    det = Detector(**params).fit(list(lake.iter_runs(train, columns=channels)))
    exceed = np.zeros((len(alphas), len(det.groups_)), dtype=np.int64)
    known = np.zeros(len(det.groups_), dtype=np.int64)
    flagged, statistics = 0, []
    for rid, df in lake.iter_runs(test, columns=det.channels_):
        samples, runs = det.score(df.assign(run_id=rid))
        score = samples[[f"{g}.score" for g in det.groups_]].to_numpy(dtype=np.float64)
        exceed += exceedances(score, alphas, det.sample_alpha)
        known += np.isfinite(score).sum(0)
        flagged += int((runs["verdict"] == "anomalous").sum())
        statistics.append(float(runs["statistic"].iloc[0]))
    return det, flagged, exceed, known, statistics


def calibration_study(
    lake: Lake | str | Path,
    *,
    where: Mapping[str, str] | None = None,
    sizes: Sequence[int] = (10, 20),
    seeds: int = 3,
    alphas: Sequence[float] = (0.01, 0.001),
    params: Mapping[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[FitResult]:
    """Fit on R of the selected (normal) runs for each R in `sizes` and seeds 0..seeds-1, score
    the rest; one FitResult per fit. params: Detector parameters. Raises TrainingDataError
    where the selection has no run to hold out for the largest R."""
    from trajcheck.eval.engines.scores import as_lake, select_runs
    from trajcheck.eval.errors import TrainingDataError

    lake = as_lake(lake)
    ids = sorted(str(r) for r in select_runs(lake, where)["run_id"])
    if max(sizes) >= len(ids):
        raise TrainingDataError(
            f"{lake.path}: {len(ids)} selected runs; a study with R = {max(sizes)} training "
            "runs needs more, to hold some out"
        )
    out = []
    for n_train in sizes:
        for seed in range(seeds):
            train, test = split_runs(ids, n_train, seed)
            det, flagged, exceed, known, stats = _fit_and_score(
                lake, train, test, alphas, params or {}
            )
            cal = det.calibration_.as_dict()
            groups = list(det.groups_)
            out.append(
                FitResult(n_train, seed, train, test, cal, flagged, groups, exceed, known, stats)
            )
            if progress is not None:
                progress(f"R = {n_train}, seed {seed}: {flagged} of {len(test)} flagged")
    return out


def summarize_study(fits: Sequence[FitResult], alphas: Sequence[float]) -> dict[str, Any]:
    """Per R: the run false-alarm rate (k of n, Clopper-Pearson 95 %), the stated rate, and per
    alpha the per-group sample exceedance pooled over the fits (ratio to alpha: min, median,
    max, groups within [0.5, 2] x alpha)."""
    from trajcheck.eval.detect.calibration import clopper_pearson

    summary: dict[str, Any] = {}
    for n_train in sorted({f.n_train for f in fits}):
        group = [f for f in fits if f.n_train == n_train]
        k = sum(f.flagged for f in group)
        n = sum(len(f.test) for f in group)
        exceed = sum(f.exceed for f in group)
        known = np.maximum(sum(f.known for f in group), 1)
        per_alpha = {}
        for i, a in enumerate(alphas):
            ratio = exceed[i] / known / a
            per_alpha[str(a)] = {
                "groups": dict(zip(group[0].groups, (exceed[i] / known).tolist(), strict=True)),
                "ratio_min": float(ratio.min()),
                "ratio_median": float(np.median(ratio)),
                "ratio_max": float(ratio.max()),
                "within_half_to_double": int(((ratio >= 0.5) & (ratio <= 2.0)).sum()),
                "n_groups": int(ratio.size),
            }
        cal = group[0].calibration
        summary[str(n_train)] = {
            "fits": len(group),
            "rule": sorted({f.calibration["rule"] for f in group}),
            "stated_rate": [f.calibration["rate"] for f in group],
            "nominal": cal["nominal"],
            "flagged": k,
            "held_out": n,
            "rate": k / n if n else math.nan,
            "interval": list(clopper_pearson(k, n)) if n else [math.nan, math.nan],
            "samples": per_alpha,
        }
    return summary


def format_study(summary: Mapping[str, Any]) -> str:
    """The study as Markdown: one line per R for runs, one per R and alpha for samples."""
    lines = [
        "| R | fits | rule | stated rate | false alarms | rate [95 % CP] |",
        "|---|---|---|---|---|---|",
    ]
    for r, s in summary.items():
        lo, hi = s["interval"]
        stated = ", ".join(f"{x:.1%}" for x in sorted(set(s["stated_rate"])))
        lines.append(
            f"| {r} | {s['fits']} | {', '.join(s['rule'])} | {stated} | "
            f"{s['flagged']} of {s['held_out']} | {s['rate']:.1%} [{lo:.1%}, {hi:.1%}] |"
        )
    lines += [
        "",
        "| R | alpha | exceedance / alpha: min | median | max | groups in [0.5, 2] x |",
        "|---|---|---|---|---|---|",
    ]
    for r, s in summary.items():
        for a, e in s["samples"].items():
            lines.append(
                f"| {r} | {a} | {e['ratio_min']:.2f} | {e['ratio_median']:.2f} | "
                f"{e['ratio_max']:.2f} | {e['within_half_to_double']} of {e['n_groups']} |"
            )
    return "\n".join(lines)


def calibrate(
    lake: Annotated[Path, typer.Option("--lake", help="Lake folder with normal runs.")],
    where: WhereOption = None,
    runs: Annotated[
        list[int] | None,
        typer.Option("--runs", help="Training runs R per fit; repeatable (default 10 and 20)."),
    ] = None,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Training sets per R.")] = 3,
    alpha: Annotated[
        list[float] | None,
        typer.Option("--alpha", help="Sample tail probabilities to check; repeatable."),
    ] = None,
    false_alarm_rate: Annotated[
        float, typer.Option("--false-alarm-rate", help="Run rate asked for.")
    ] = 0.05,
    out: Annotated[
        Path | None, typer.Option("--out", help="Also write the study as JSON here.")
    ] = None,
    device: DeviceOption = None,
) -> None:
    """Measure the sample and run false-alarm rates on held-out normal runs of the lake.
    \f

    The selected runs must be normal. Prints `format_study`; writes the per-fit results and the
    summary as JSON to `out`. Too few runs raise TrainingDataError (exit 1, one line).
    """
    from trajcheck.core.files import write_text_atomic
    from trajcheck.core.jsonio import to_json

    sizes = runs or [10, 20]
    alphas = alpha or [0.01, 0.001]
    fits = calibration_study(
        lake,
        where=parse_where(where),
        sizes=sizes,
        seeds=seeds,
        alphas=alphas,
        params={"false_alarm_rate": false_alarm_rate, "device": device},
        progress=lambda line: typer.echo(line, err=True),
    )
    summary = summarize_study(fits, alphas)
    typer.echo(format_study(summary))
    if out is not None:
        record = {"summary": summary, "fits": [f.__dict__ for f in fits]}
        write_text_atomic(out, to_json(record, indent=1, sort_keys=True) + "\n")


def register(app: typer.Typer) -> None:
    """Add the `calibrate` command to `app`."""
    app.command("calibrate")(user_errors(calibrate))
