"""`trajcheck calibrate`: measure the false-alarm rates a detector delivers on your own lake.

Fit on R normal runs, score the other normal runs (or every run of a held-out lake), count: per
joint group, the share of known samples beyond the sample threshold at each alpha (against the
nominal alpha), and the share of held-out runs flagged (against the stated run rate, with a
Clopper-Pearson interval, pooled and per fit), for each R and several training sets, random or
disjoint (docs/method.md §6.5). Every held-out run is normal by the selection, so every flag is
a false alarm. Fault runs, if given, are scored by every fit and counted per kind (the
dose-response at the delivered rate).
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
    import pandas as pd

    from trajcheck.ingest import Lake

__all__ = [
    "FitResult",
    "RunSelection",
    "calibrate",
    "calibration_study",
    "disjoint_sets",
    "format_study",
    "register",
    "split_runs",
    "summarize_study",
]


@dataclass
class FitResult:
    """One training set of a calibration study and what its held-out runs gave.

    n_train: R. seed: the split's seed (with disjoint sets: the set's index). train, test: run
    ids. calibration: the fitted rule (`RunCalibration.as_dict`). flagged: held-out normal runs
    flagged anomalous. groups: group names. exceed: (A, G) known (sample, group) pairs with
    p < alpha, per alpha. known: (G,) known pairs. statistics: each held-out run's reported
    statistic (1 = the threshold). faults: fault kind (the `faults_by` column's value) ->
    [runs flagged, runs scored]. fall_lead_s: fault kind -> first alarm minus the recorded
    fall start, seconds, per flagged run that has one.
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
    faults: dict[str, list[int]] = field(default_factory=dict)
    fall_lead_s: dict[str, list[float]] = field(default_factory=dict)


@dataclass(frozen=True)
class RunSelection:
    """Runs of a lake to score with every fit: the lake, a `where` filter, and (for fault runs)
    the runs-table column whose value names each run's kind (e.g. "scenario")."""

    lake: Any
    where: Mapping[str, str] | None = None
    by: str | None = None


def split_runs(run_ids: Sequence[str], n_train: int, seed: int) -> tuple[list[str], list[str]]:
    """A random training set of n_train runs (numpy seed `seed`) and the rest, held out."""
    order = np.random.default_rng(seed).permutation(len(run_ids))
    ids = [run_ids[i] for i in order]
    return sorted(ids[:n_train]), sorted(ids[n_train:])


def disjoint_sets(run_ids: Sequence[str], n_train: int, n_sets: int) -> list[list[str]]:
    """n_sets disjoint training sets of n_train runs: consecutive blocks of one permutation
    (numpy seed 0), so no run trains two fits of one R; the blocks of 2R are unions of two
    blocks of R. Raises TrainingDataError where the runs do not make n_sets blocks."""
    from trajcheck.eval.errors import TrainingDataError

    if n_train * n_sets > len(run_ids):
        raise TrainingDataError(
            f"{len(run_ids)} selected runs make {len(run_ids) // n_train} disjoint training "
            f"sets of R = {n_train}, not {n_sets}"
        )
    order = np.random.default_rng(0).permutation(len(run_ids))
    ids = [run_ids[i] for i in order]
    return [sorted(ids[k * n_train : (k + 1) * n_train]) for k in range(n_sets)]


def _selected(sel: RunSelection) -> tuple[Lake, pd.DataFrame]:
    from trajcheck.eval.engines.scores import as_lake, select_runs

    lake = as_lake(sel.lake)
    return lake, select_runs(lake, sel.where)


def _fit(lake: Lake, train: list[str], params: Mapping[str, Any]) -> Any:
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.detect.groups import is_channel

    channels = [c for c in lake.channels(train) if is_channel(c)]
    return Detector(**params).fit(list(lake.iter_runs(train, columns=channels)))


def _score_normal(
    det: Any, lake: Lake, test: list[str], alphas: Sequence[float]
) -> tuple[int, np.ndarray, np.ndarray, list[float]]:
    """Score the normal runs `test`: (flagged, exceed (A, G), known (G,), statistics)."""
    from trajcheck.eval.detect.calibration import exceedances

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
    return flagged, exceed, known, statistics


def _score_faults(
    det: Any, sel: RunSelection
) -> tuple[dict[str, list[int]], dict[str, list[float]]]:
    """Score the fault runs of `sel`: per kind [flagged, runs], and the first alarm minus the
    recorded fall start (seconds) of each flagged run with one."""
    lake, table = _selected(sel)
    by = sel.by or "scenario"
    kinds = dict(zip(table["run_id"].astype(str), table[by].astype(str), strict=True))
    falls = dict(zip(table["run_id"].astype(str), table["fall_start_s"], strict=True))
    counts: dict[str, list[int]] = {}
    lead: dict[str, list[float]] = {}
    for rid, df in lake.iter_runs(sorted(kinds), columns=det.channels_):
        _, runs = det.score(df.assign(run_id=rid))
        row = runs.iloc[0]
        hit = row["verdict"] == "anomalous"
        c = counts.setdefault(kinds[rid], [0, 0])
        c[0] += int(hit)
        c[1] += 1
        fall = falls[rid]
        if hit and fall is not None and np.isfinite(fall):
            lead.setdefault(kinds[rid], []).append(float(row["first_anomaly_s"]) - float(fall))
    return counts, lead


def _training_sets(
    ids: list[str], n_train: int, seeds: int, *, disjoint: bool, held_out: bool
) -> list[tuple[list[str], list[str]]]:
    """(train, rest) per fit of one R: random splits (seed k) or disjoint blocks."""
    if disjoint:
        sets = disjoint_sets(ids, n_train, seeds)
        return [(s, [] if held_out else sorted(set(ids) - set(s))) for s in sets]
    return [split_runs(ids, n_train, seed) for seed in range(seeds)]


def calibration_study(
    lake: Lake | str | Path,
    *,
    where: Mapping[str, str] | None = None,
    sizes: Sequence[int] = (10, 20),
    seeds: int = 3,
    alphas: Sequence[float] = (0.01, 0.001),
    params: Mapping[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
    held_out: RunSelection | None = None,
    faults: RunSelection | None = None,
    disjoint: bool = False,
) -> list[FitResult]:
    """Fit on R of the selected (normal) runs for each R in `sizes` and `seeds` training sets,
    score held-out normal runs; one FitResult per fit. params: Detector parameters.

    Training sets: random (numpy seed 0..seeds-1), or with `disjoint` consecutive blocks of one
    permutation (`disjoint_sets`). Held out: the other selected runs, or with `held_out` every
    run it selects (e.g. another lake), scored by every fit. `faults`: runs scored by every fit
    and counted per kind (dose-response). Raises TrainingDataError where the selection has no
    run to hold out for the largest R, or too few runs for the disjoint sets.
    """
    from trajcheck.eval.errors import TrainingDataError

    train_lake, table = _selected(RunSelection(lake, where))
    ids = sorted(str(r) for r in table["run_id"])
    if held_out is None and max(sizes) >= len(ids):
        raise TrainingDataError(
            f"{train_lake.path}: {len(ids)} selected runs; a study with R = {max(sizes)} "
            "training runs needs more, to hold some out"
        )
    test_lake = train_lake
    fixed_test: list[str] | None = None
    if held_out is not None:
        test_lake, test_table = _selected(held_out)
        fixed_test = sorted(str(r) for r in test_table["run_id"])
    out = []
    for n_train in sizes:
        splits = _training_sets(
            ids, n_train, seeds, disjoint=disjoint, held_out=held_out is not None
        )
        for seed, (train, rest) in enumerate(splits):
            test = rest if fixed_test is None else fixed_test
            det = _fit(train_lake, train, params or {})
            flagged, exceed, known, stats = _score_normal(det, test_lake, test, alphas)
            fault_counts, lead = _score_faults(det, faults) if faults is not None else ({}, {})
            out.append(
                FitResult(
                    n_train, seed, train, test, det.calibration_.as_dict(), flagged,
                    list(det.groups_), exceed, known, stats, fault_counts, lead,
                )
            )  # fmt: skip
            if progress is not None:
                progress(f"R = {n_train}, set {seed}: {flagged} of {len(test)} flagged")
    return out


def summarize_study(fits: Sequence[FitResult], alphas: Sequence[float]) -> dict[str, Any]:
    """Per R: the run false-alarm rate pooled over the fits and per fit (k of n, Clopper-Pearson
    95 %), the stated rate, per alpha the per-group sample exceedance pooled over the fits
    (ratio to alpha: min, median, max, groups within [0.5, 2] x alpha), and per fault kind the
    runs flagged by each fit (and the first alarm minus the fall start, where recorded)."""
    from trajcheck.eval.detect.calibration import clopper_pearson

    def rate(k: int, n: int) -> dict[str, Any]:
        ci = list(clopper_pearson(k, n)) if n else [math.nan, math.nan]
        return {"flagged": k, "held_out": n, "rate": k / n if n else math.nan, "interval": ci}

    summary: dict[str, Any] = {}
    for n_train in sorted({f.n_train for f in fits}):
        group = [f for f in fits if f.n_train == n_train]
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
                "outside": {
                    g: float(r)
                    for g, r in zip(group[0].groups, ratio.tolist(), strict=True)
                    if not 0.5 <= r <= 2.0
                },
            }
        kinds = sorted({k for f in group for k in f.faults})
        summary[str(n_train)] = {
            "fits": len(group),
            "rule": sorted({f.calibration["rule"] for f in group}),
            "stated_rate": [f.calibration["rate"] for f in group],
            "nominal": group[0].calibration["nominal"],
            **rate(sum(f.flagged for f in group), sum(len(f.test) for f in group)),
            "per_fit": [
                rate(f.flagged, len(f.test))
                | {
                    "set": f.seed,
                    "rule": f.calibration["rule"],
                    "thresholds": f.calibration["thresholds"],
                    "normality_p": f.calibration["normality_p"],
                }
                for f in group
            ],
            "samples": per_alpha,
            "faults": {k: [f.faults.get(k, [0, 0]) for f in group] for k in kinds},
            "fall_lead_s": {
                k: [f.fall_lead_s.get(k, []) for f in group]
                for k in kinds
                if any(k in f.fall_lead_s for f in group)
            },
        }
    return summary


def format_study(summary: Mapping[str, Any]) -> str:
    """The study as Markdown: runs per R (pooled, then per fit), samples per R and alpha, and
    the dose-response (runs flagged per fault kind and fit)."""
    pct = "{:.1%}".format
    lines = [
        "| R | fits | rule | stated rate | false alarms | rate [95 % CP] | per fit |",
        "|---|---|---|---|---|---|---|",
    ]
    for r, s in summary.items():
        lo, hi = s["interval"]
        stated = ", ".join(pct(x) for x in sorted(set(s["stated_rate"])))
        per_fit = ", ".join(f"{p['flagged']}/{p['held_out']}" for p in s["per_fit"])
        lines.append(
            f"| {r} | {s['fits']} | {', '.join(s['rule'])} | {stated} | "
            f"{s['flagged']} of {s['held_out']} | {pct(s['rate'])} [{pct(lo)}, {pct(hi)}] | "
            f"{per_fit} |"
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
    if any(s["faults"] for s in summary.values()):
        lines += ["", "| R | fault | runs flagged per fit |", "|---|---|---|"]
        for r, s in summary.items():
            for kind, per_fit in s["faults"].items():
                cells = ", ".join(f"{k}/{n}" for k, n in per_fit)
                lines.append(f"| {r} | {kind} | {cells} |")
    return "\n".join(lines)


def calibrate(
    lake: Annotated[Path, typer.Option("--lake", help="Lake folder with normal runs.")],
    where: WhereOption = None,
    runs: Annotated[
        list[int] | None,
        typer.Option("--runs", help="Training runs R per fit; repeatable (default 10 and 20)."),
    ] = None,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Training sets per R.")] = 3,
    disjoint: Annotated[
        bool,
        typer.Option("--disjoint", help="Disjoint training sets (blocks of one permutation)."),
    ] = False,
    held_out_lake: Annotated[
        Path | None,
        typer.Option("--held-out-lake", help="Score every (normal) run of this lake instead."),
    ] = None,
    held_out_where: Annotated[
        list[str] | None,
        typer.Option("--held-out-where", help="COLUMN=VALUE filter on the held-out runs."),
    ] = None,
    faults_lake: Annotated[
        Path | None,
        typer.Option("--faults-lake", help="Also score these fault runs (dose-response)."),
    ] = None,
    faults_where: Annotated[
        list[str] | None,
        typer.Option("--faults-where", help="COLUMN=VALUE filter on the fault runs."),
    ] = None,
    faults_by: Annotated[
        str, typer.Option("--faults-by", help="Runs-table column naming the fault kind.")
    ] = "scenario",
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

    The selected runs (and the held-out lake's) must be normal. Prints `format_study`; writes
    the per-fit results and the summary as JSON to `out`. Too few runs raise
    TrainingDataError (exit 1, one line).
    """
    from trajcheck.core.files import write_text_atomic
    from trajcheck.core.jsonio import to_json

    sizes = runs or [10, 20]
    alphas = alpha or [0.01, 0.001]
    held = None
    if held_out_lake is not None:
        held = RunSelection(held_out_lake, parse_where(held_out_where))
    faults = None
    if faults_lake is not None:
        faults = RunSelection(faults_lake, parse_where(faults_where), faults_by)
    fits = calibration_study(
        lake,
        where=parse_where(where),
        sizes=sizes,
        seeds=seeds,
        alphas=alphas,
        params={"false_alarm_rate": false_alarm_rate, "device": device},
        progress=lambda line: typer.echo(line, err=True),
        held_out=held,
        faults=faults,
        disjoint=disjoint,
    )
    summary = summarize_study(fits, alphas)
    typer.echo(format_study(summary))
    if out is not None:
        record = {"summary": summary, "fits": [f.__dict__ for f in fits]}
        write_text_atomic(out, to_json(record, indent=1, sort_keys=True) + "\n")


def register(app: typer.Typer) -> None:
    """Add the `calibrate` command to `app`."""
    app.command("calibrate")(user_errors(calibrate))
