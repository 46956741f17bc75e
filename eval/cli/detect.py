"""`trajcheck fit` and `trajcheck score`: the detector over the lake.

A thin layer over `trajcheck.eval.engines.local`: parse options, call the API, print.
"""

from __future__ import annotations

import enum
from pathlib import Path

import typer

from trajcheck.eval.cli.support import user_errors
from trajcheck.eval.errors import DetectorFileError


def parse_where(items: list[str] | None) -> dict[str, str]:
    """`["scenario=normal", "behavior=walk"]` -> {"scenario": "normal", "behavior": "walk"}."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise typer.BadParameter(f"--where {item!r}: expected COLUMN=VALUE")
        out[key.strip()] = value.strip()
    return out


class Engine(str, enum.Enum):
    """Where `trajcheck score` runs: this process, or a Ray cluster (trajcheck[ray])."""

    local = "local"
    ray = "ray"


def register(app: typer.Typer) -> None:
    """Add the `fit` and `score` commands to `app`."""

    @app.command("fit")
    @user_errors
    def fit(
        lake: Path = typer.Option(..., "--lake", help="Lake folder (from `trajcheck ingest`)."),
        out: Path = typer.Option(..., "--out", help="Model file to write (safetensors)."),
        where: list[str] = typer.Option(
            None, "--where", help="COLUMN=VALUE filter on the runs table; repeatable."
        ),
        false_alarm_rate: float = typer.Option(
            0.05, "--false-alarm-rate", help="Share of normal runs the run rule may flag."
        ),
        sample_alpha: float = typer.Option(
            0.01, "--sample-alpha", help="Per-sample tail probability of the threshold."
        ),
        window: float = typer.Option(0.3, "--window", help="Projection window, seconds."),
        device: str = typer.Option(None, "--device", help="torch device (default: cuda if any)."),
    ) -> None:
        """Fit the detector of a behaviour from normal runs in the lake."""
        from trajcheck.eval.engines.local import fit_lake

        det = fit_lake(
            lake,
            where=parse_where(where),
            out=out,
            false_alarm_rate=false_alarm_rate,
            sample_alpha=sample_alpha,
            window_s=window,
            device=device,
        )
        typer.echo(
            f"fitted on {det.n_runs_} runs, {len(det.channels_)} channels "
            f"({len(det.groups_)} groups); run thresholds {det.thresholds_[0]:.4g} (window), "
            f"{det.thresholds_[1]:.4g} (whole run); wrote {out}"
        )

    @app.command("score")
    @user_errors
    def score(
        model: Path = typer.Option(..., "--model", help="Model file from `trajcheck fit`."),
        lake: Path = typer.Option(..., "--lake", help="Lake folder to score."),
        out: Path = typer.Option(..., "--out", help="SCORES folder (samples/ and runs.parquet)."),
        where: list[str] = typer.Option(
            None, "--where", help="COLUMN=VALUE filter on the runs table; repeatable."
        ),
        force: bool = typer.Option(False, "--force", help="Rescore runs already scored."),
        device: str = typer.Option(None, "--device", help="torch device (default: cuda if any)."),
        engine: Engine = typer.Option(
            Engine.local, "--engine", help="local (this process) or ray (Ray Data; trajcheck[ray])."
        ),
        address: str = typer.Option(
            None,
            "--address",
            help="Ray cluster to join (auto, HOST:PORT, ray://HOST:PORT); default: a local Ray.",
        ),
    ) -> None:
        """Score runs in the lake against a fitted detector."""
        from trajcheck.eval.detect.estimator import Detector
        from trajcheck.eval.engines.local import score_lake

        if address is not None and engine is not Engine.ray:
            raise typer.BadParameter("--address needs --engine ray", param_hint="--address")
        if not model.is_file():
            raise DetectorFileError(f"{model}: no such model file")
        if engine is Engine.ray:
            from trajcheck.eval.engines.ray import score_lake_ray

            # The driver only plans and merges: the model's tensors stay off its GPU.
            det = Detector.load(model, device="cpu")
            report = score_lake_ray(
                det,
                lake,
                out,
                where=parse_where(where),
                force=force,
                address=address,
                device=device,
            )
        else:
            det = Detector.load(model, device=device)
            report = score_lake(det, lake, out, where=parse_where(where), force=force)
        rows = report.runs[report.runs["run_id"].isin(report.scored + report.skipped)]
        counts = rows["verdict"].value_counts().to_dict()
        summary = ", ".join(f"{counts[k]} {k}" for k in sorted(counts))
        typer.echo(
            f"scored {len(report.scored)} runs, skipped {len(report.skipped)} already scored; "
            f"{summary or 'no runs'}; wrote {out}"
        )
