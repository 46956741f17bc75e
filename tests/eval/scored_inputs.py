"""A small scored lake for the report's figure, plot, export and estimator tests: 7 normal
two-knee runs (the training runs), 1 normal held-out run and 1 with a knee fault (+8 N m on the
left knee after 1.2 s), ingested, fitted and scored through the `trajcheck` commands."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lake_inputs import write_wide_run
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.engines.local import fit_lake
from trajcheck.ingest import Lake, ingest_paths


@dataclass(frozen=True)
class Scored:
    """The folders of a scored lake and the run ids by source file name."""

    lake: Path
    model: Path
    scores: Path
    ids: dict[str, str]  # source file name -> run_id


def make_scored(root: Path) -> Scored:
    """Write, ingest, fit (fixed rho and knots: seconds) and score the runs under `root`."""
    rng = np.random.default_rng(11)
    src = root / "src"
    src.mkdir(parents=True)
    for i in range(7):
        write_wide_run(src / f"train{i}.parquet", rng, scenario="normal")
    write_wide_run(src / "heldout.parquet", rng, scenario="heldout")
    write_wide_run(src / "knee.parquet", rng, scenario="knee", knee=8.0)
    lake = root / "lake"
    ingest_paths([src], lake, strict=True, com=False)
    model = root / "walk.trajcheck"
    fit_lake(lake, where={"scenario": "normal"}, out=model, device="cpu", rho=1e-3, knots=20)
    scores = root / "scores"
    args = ["score", "--model", str(model), "--lake", str(lake), "--out", str(scores)]
    result = CliRunner().invoke(app, [*args, "--device", "cpu"])
    assert result.exit_code == 0, result.output
    runs = Lake(lake).runs()
    ids = {Path(p).name: str(r) for r, p in zip(runs["run_id"], runs["source_path"], strict=True)}
    return Scored(lake, model, scores, ids)
