"""`trajcheck report` in-process: exit codes, JSON, truth from a real (small) lake.

Through the command line (CliRunner) and as the plain function `trajcheck.eval.cli.report.report`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import typer
from click.testing import Result
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.cli.report import EXIT_FLAGGED, FailOn, flagged, report
from trajcheck.eval.errors import ReportError
from trajcheck.ingest import Lake, ingest_paths

runner = CliRunner()
T0_NS = 1_700_000_000_000_000_000


def _source(path: Path, scenario: str, *, start_ns: int, faulty: bool) -> None:
    """A wide simulator-style Parquet run with its ground truth in the key-value metadata."""
    t_ns = start_ns + np.arange(0, 4_000_000_000, 10_000_000, dtype=np.int64)
    cols: dict[str, np.ndarray] = {"t_ns": t_ns, "t": t_ns * 1e-9}
    for j in ("l_leg_kny", "l_leg_hpy"):
        for f in ("position", "velocity", "effort"):
            cols[f"{j}.{f}"] = np.sin(np.arange(len(t_ns)) * 0.05)
    onset = start_ns + 1_000_000_000
    truth = {
        "schema": "trajcheck.truth/1",
        "robot": "atlas_like",
        "behavior": "walk",
        "scenario": scenario,
        "seed": 1,
        "steps": 6,
        "faults": [{"kind": "link_mass_scale", "link": "l_lleg", "value": 3.0}] if faulty else [],
        "sim_start_ns": start_ns,
        "fault_onset_ns": onset if faulty else None,
        "fall_start_ns": None,
        "anomalous_intervals_ns": [[onset, int(t_ns[-1])]] if faulty else [],
        "recording": {},
    }
    table = pa.table(cols).replace_schema_metadata({"trajcheck.truth": json.dumps(truth)})
    pq.write_table(table, path)


@pytest.fixture(scope="module")
def lake(tmp_path_factory: pytest.TempPathFactory) -> Lake:
    root = tmp_path_factory.mktemp("lake")
    (root / "src").mkdir()
    for k, (scenario, faulty) in enumerate(
        [("normal", False), ("normal", False), ("mass_x3", True)]
    ):
        _source(
            root / "src" / f"run{k}.parquet", scenario, start_ns=T0_NS + k * 10**11, faulty=faulty
        )
    ingest_paths([root / "src"], root / "lake", com=False, strict=True)
    return Lake(root / "lake")


def _scores(root: Path, lake: Lake, *, flag_normal: bool = False) -> Path:
    runs = lake.runs()
    scores = root / "SCORES"
    (scores / "samples").mkdir(parents=True)
    parts, rows = [], []
    for run_id, scenario in zip(runs["run_id"], runs["scenario"], strict=True):
        t = lake.read_run(run_id, columns=[])["t"].to_numpy()
        faulty = scenario == "mass_x3" or (flag_normal and run_id == runs["run_id"][0])
        label = np.where(faulty & (t > 2.0), "anomalous", "normal")
        parts.append(
            pd.DataFrame(
                {
                    "run_id": run_id,
                    "t": t,
                    "score": np.where(label == "anomalous", 5.0, 0.5),
                    "label": label,
                }
            )
        )
        rows.append(
            {
                "run_id": run_id,
                "verdict": "anomalous" if faulty else "normal",
                "statistic": 5.0 if faulty else 0.5,
                "threshold": 1.0,
                "first_anomaly_s": 2.0 if faulty else None,
                "top_channels": ["l_leg_kny.effort"] if faulty else [],
            }
        )
    pd.concat(parts).to_parquet(scores / "samples" / "part-0.parquet", index=False)
    pd.DataFrame(rows).to_parquet(scores / "runs.parquet", index=False)
    return scores


def _report(scores: Path, out: Path, *options: str) -> Result:
    """`trajcheck report SCORES --out OUT OPTIONS...`, in-process."""
    return runner.invoke(app, ["report", str(scores), "--out", str(out), *options])


def test_report_with_a_lake_computes_metrics_and_writes_both_files(
    lake: Lake, tmp_path: Path
) -> None:
    scores = _scores(tmp_path, lake)
    result = _report(
        scores, tmp_path / "r", "--lake", str(lake.path), "--json", "--bootstrap", "50"
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    m = doc["metrics"]
    assert m["detection_rate"]["value"] == 1.0
    assert m["false_alarm_rate"]["value"] == 0.0
    # Truth from 1.0 s (the stamp-clock onset placed on t), flags from 2.0 s to 3.99 s.
    assert m["sample_precision"]["value"] == 1.0
    assert m["sample_recall"]["value"] == pytest.approx(199 / 300)
    assert m["time_to_detection_median_s"]["value"] == pytest.approx(1.01)
    assert m["top1_attribution"]["value"] == 1.0
    assert (tmp_path / "r" / "report.html").is_file()
    assert (tmp_path / "r" / "report.md").is_file()


def test_table_output_names_the_report_files(lake: Lake, tmp_path: Path) -> None:
    scores = _scores(tmp_path, lake)
    result = _report(scores, tmp_path / "r", "--lake", str(lake.path), "--bootstrap", "20")
    assert result.exit_code == 0, result.output
    assert "mass_x3" in result.output
    assert "Detection rate" in result.output
    assert f"Report: {tmp_path / 'r' / 'report.html'}" in result.output.replace("\n", "")


def test_fail_on_anomalous_exits_non_zero_only_when_a_run_is_anomalous(
    lake: Lake, tmp_path: Path
) -> None:
    scores = _scores(tmp_path, lake)

    def exit_code(*options: str) -> int:
        return _report(scores, tmp_path / "r", "--bootstrap", "0", *options).exit_code

    assert exit_code() == 0
    assert exit_code("--fail-on", "anomalous") == 3
    runs = pd.read_parquet(scores / "runs.parquet").assign(verdict="normal")
    runs.to_parquet(scores / "runs.parquet")
    assert exit_code("--fail-on", "anomalous") == 0
    runs.loc[0, "verdict"] = "unknown"
    runs.to_parquet(scores / "runs.parquet")
    assert exit_code("--fail-on", "anomalous") == 0
    assert exit_code("--fail-on", "unknown") == 3


def test_user_errors_are_one_line_and_exit_1(lake: Lake, tmp_path: Path) -> None:
    result = _report(tmp_path / "none", tmp_path / "r")
    assert result.exit_code == 1
    assert "Error:" in result.output
    assert "no such SCORES folder" in result.output
    scores = _scores(tmp_path, lake)
    result = _report(scores, tmp_path / "r", "--lake", str(tmp_path / "nolake"))
    assert result.exit_code == 1
    assert "no such lake folder" in result.output
    result = _report(scores, tmp_path / "r", "--model", str(tmp_path / "none.model"))
    assert result.exit_code == 1
    assert "no such model file" in result.output


def test_recorded_lake_in_scores_meta_is_used_by_default(lake: Lake, tmp_path: Path) -> None:
    scores = _scores(tmp_path, lake, flag_normal=True)
    (scores / "meta.json").write_text(json.dumps({"lake": str(lake.path)}))
    result = _report(scores, tmp_path / "r", "--json", "--bootstrap", "0")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["lake"] == str(lake.path)
    assert doc["metrics"]["false_alarm_rate"]["value"] == 0.5


# -- the plain function, without CliRunner -------------------------------------------------------


@pytest.mark.parametrize(
    ("verdicts", "fail_on", "expected"),
    [
        (["normal", "anomalous"], None, False),
        (["normal", "anomalous"], FailOn.anomalous, True),
        (["normal", "unknown"], FailOn.anomalous, False),
        (["normal", "unknown"], FailOn.unknown, True),
        (["anomalous"], FailOn.unknown, True),
        (["normal", "normal"], FailOn.unknown, False),
        ([], FailOn.unknown, False),
    ],
)
def test_flagged_follows_fail_on(
    verdicts: list[str], fail_on: FailOn | None, expected: bool
) -> None:
    assert flagged(iter(verdicts), fail_on) is expected


def test_report_function_prints_json_and_raises_exit_3_on_fail_on(
    lake: Lake, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert EXIT_FLAGGED == 3  # 1 is for errors, 2 for unbuilt commands
    scores, out = _scores(tmp_path, lake), tmp_path / "r"
    options = {"lake": lake.path, "as_json": True, "figures": False, "bootstrap": 0}
    assert report(scores, out, **options) is None
    doc = json.loads(capsys.readouterr().out)
    assert sorted(r["verdict"] for r in doc["runs"]) == ["anomalous", "normal", "normal"]
    assert doc["metrics"]["detection_rate"]["value"] == 1.0
    assert (out / "report.md").is_file()
    assert (out / "report.html").is_file()
    with pytest.raises(typer.Exit) as info:
        report(scores, out, fail_on=FailOn.anomalous, **options)
    assert info.value.exit_code == EXIT_FLAGGED


def test_report_function_raises_the_report_error_itself(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="none: no such SCORES folder"):
        report(tmp_path / "none", tmp_path / "r")
    assert not (tmp_path / "r").exists()


# -- what a reader sees: names, multiples of the threshold, honest small-sample metrics --------


def test_runs_are_named_by_their_source_file_with_the_id_beside(lake: Lake, tmp_path: Path) -> None:
    scores = _scores(tmp_path, lake)
    result = _report(scores, tmp_path / "r", "--lake", str(lake.path), "--json", "--bootstrap", "0")
    doc = json.loads(result.stdout)
    by_id = dict(zip(lake.runs()["run_id"], lake.runs()["source_path"], strict=True))
    assert {r["run_id"]: r["name"] for r in doc["runs"]} == {
        rid: Path(src).name for rid, src in by_id.items()
    }
    md = (tmp_path / "r" / "report.md").read_text()
    row = next(line for line in md.splitlines() if "run2.parquet" in line)
    assert row.startswith("| mass_x3 | run2.parquet | anomalous | 5.00x | 2.000 |")
    assert row.rstrip(" |").endswith(
        next(r for r, s in by_id.items() if s.endswith("run2.parquet"))
    )


def test_the_run_statistic_is_shown_as_a_multiple_of_its_threshold() -> None:
    from trajcheck.eval.report.summary import times_threshold

    assert times_threshold(5.0, 1.0) == "5.00x"
    assert times_threshold(0.812, 1.0) == "0.81x"
    assert times_threshold(3.0, 2.0) == "1.50x"
    assert times_threshold(250.0, 1.0) == "250x"
    assert times_threshold(None, 1.0) == times_threshold(1.0, None) == "n/a"


def test_small_samples_get_counts_and_exact_intervals_not_spurious_digits(
    lake: Lake, tmp_path: Path
) -> None:
    # 3 runs with truth: 2 normal (no alarm), 1 faulty (flagged).
    from trajcheck.eval.report import metric_table

    scores = _scores(tmp_path, lake)
    result = _report(scores, tmp_path / "r", "--lake", str(lake.path), "--json", "--bootstrap", "9")
    rows = {row[0]: row[1:] for row in metric_table(json.loads(result.stdout))}
    assert rows["False alarms on normal runs (share flagged)"] == [
        "0 of 2 (0 %)",
        "95 % [0 %, 84 %] (exact)",
        "2, 0 alarm(s)",
    ]
    assert rows["Detection rate at the operating point (faulty runs flagged)"][:2] == [
        "1 of 1 (100 %)",
        "95 % [3 %, 100 %] (exact)",
    ]
    assert rows["Run-level ROC AUC (run statistic)"][:2] == ["1.00", "none (3 runs)"]
    md = (tmp_path / "r" / "report.md").read_text()
    assert "[0.0 %, 0.0 %]" not in md
    assert "Clopper-Pearson" in md


def test_the_report_says_which_trajcheck_wrote_it_and_when(lake: Lake, tmp_path: Path) -> None:
    from trajcheck.core.version import tool_version
    from trajcheck.eval.report import report_from_paths

    scores = _scores(tmp_path, lake)
    done = report_from_paths(scores, tmp_path / "r", lake=lake.path, n_boot=0, date="2026-01-02")
    first = f"trajcheck {tool_version()}, report of 2026-01-02."
    assert done.summary["about"] == {
        "trajcheck": tool_version(),
        "date": "2026-01-02",
        "model": None,
    }
    assert done.markdown.read_text().splitlines()[2] == first
    assert f"<p>{first}</p>" in done.html.read_text()
