"""The comparison tables: dose-response limits, the Markdown table, the compare command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from trajcheck.eval import cli_compare
from trajcheck.eval.baselines.compare import (
    comparison_markdown,
    dose_response,
    dose_response_markdown,
    write_scores,
)


def _verdicts(flags: dict[str, bool]) -> pd.DataFrame:
    return pd.DataFrame(
        {"run_id": list(flags), "verdict": ["anomalous" if f else "normal" for f in flags.values()]}
    )


def test_dose_response_finds_the_smallest_level_detected_from_there_on() -> None:
    levels = {"mass": {f"m{lv}-{k}": lv for lv in (1.5, 2.0, 3.0) for k in range(10)}}
    # Method a: 9/10 at 2.0 and 10/10 at 3.0; 5/10 at 1.5 -> limit 2.0.
    a = {f"m1.5-{k}": k < 5 for k in range(10)}
    a |= {f"m2.0-{k}": k < 9 for k in range(10)} | {f"m3.0-{k}": True for k in range(10)}
    # Method b: lucky 9/10 at 1.5, then 8/10 at 2.0 -> only 3.0 counts (monotone reading).
    b = {f"m1.5-{k}": k < 9 for k in range(10)}
    b |= {f"m2.0-{k}": k < 8 for k in range(10)} | {f"m3.0-{k}": k < 9 for k in range(10)}
    c = dict.fromkeys(a, False)
    table = dose_response({"a": _verdicts(a), "b": _verdicts(b), "c": _verdicts(c)}, levels)
    limit = table.groupby("method")["smallest"].first()
    assert limit["a"] == 2.0
    assert limit["b"] == 3.0
    assert math.isnan(limit["c"])
    row = table[(table["method"] == "a") & (table["level"] == 2.0)].iloc[0]
    assert row["share"] == pytest.approx(0.9)
    assert row["runs"] == 10
    text = dose_response_markdown(table, 0.9)
    assert "| a | 50% | 90% | 100% | 2 |" in text
    assert "| c | 0% | 0% | 0% | none |" in text


def test_comparison_markdown_has_one_row_per_method_with_intervals() -> None:
    metric = {"value": 0.9, "ci": [0.8, 1.0], "n": 10}
    summaries = {
        "trajcheck": {"metrics": {"detection_rate": metric, "run_roc_auc": metric}},
        "stumpy-mp": {"metrics": None},
    }
    text = comparison_markdown(summaries)
    lines = text.strip().splitlines()
    assert lines[0].startswith("| method | run ROC AUC | detection |")
    assert lines[2].startswith("| trajcheck | 0.900 [0.800, 1.000] | 90% [80%, 100%] |")
    assert lines[3].startswith("| stumpy-mp | n/a |")


def test_compare_command_rejects_unknown_methods() -> None:
    app = typer.Typer()
    cli_compare.register(app)
    result = CliRunner().invoke(app, ["--methods", "svm,pyod-lof"])
    assert result.exit_code == 1
    assert "Error: --methods: unknown baseline(s) svm" in result.output
    helped = CliRunner().invoke(app, ["--help"])
    assert "matrix profile" in helped.output


def test_write_scores_replaces_the_folder_and_records_it_last(tmp_path: Path) -> None:
    out = tmp_path / "lof"
    (out / "samples").mkdir(parents=True)
    (out / "samples" / "stale.parquet").write_bytes(b"old")
    samples = pd.DataFrame({"run_id": ["r1"], "t": [0.0], "score": [1.5], "label": ["normal"]})
    runs = pd.DataFrame({"run_id": ["r1"], "verdict": ["normal"]})
    write_scores(out, samples, runs, lake=tmp_path / "lake", method="pyod-lof", inputs="k")
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["part-0.parquet"]
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), runs)
    meta = (out / "meta.json").read_text()
    assert json.loads(meta) == {"lake": str(tmp_path / "lake"), "method": "pyod-lof", "inputs": "k"}
    assert meta.startswith('{\n  "lake": ')  # indent=2, as before
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # atomic: no leftovers

    def broken(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    # A crash half way leaves no record over tables it does not describe: a rerun redoes it.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pd.DataFrame, "to_parquet", broken)
        with pytest.raises(OSError, match="disk full"):
            write_scores(out, samples, runs, lake="x", method="pyod-lof", inputs="k2")
    assert not (out / "meta.json").exists()
