"""The nightly job (`trajcheck run`, `experiment.job`) and the SCORES record `score` writes.

Toy runs: one knee (position, velocity, effort) at 100 Hz for 2.4 s, wide Parquet files with
their ground truth, so that a fit on 7 runs takes seconds. Each test runs its own nights in its
own work folder.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from trajcheck.core.toml import parse_toml
from trajcheck.eval.cli import app
from trajcheck.eval.errors import EmptySelectionError, JobError
from trajcheck.eval.experiment.job import (
    EXIT_FLAGGED,
    load_job,
    parse_job,
    run_job,
)

runner = CliRunner()
KNEE = "l_leg_kny"
T0 = 1_700_000_000_000_000_000


def toy_log(path: Path, seed: int, *, scenario: str = "normal", fault: float = 0.0) -> Path:
    """One toy walk: a 1 Hz knee swing with per-run phase and noise; `fault` N m of extra
    knee effort from 1.2 s (anomalous from there, as its truth says)."""
    rng = np.random.default_rng(seed)
    n = 240
    t = np.arange(n) * 0.01 + rng.normal(0.0, 1e-4, n)
    t -= t[0]
    phase = 2 * np.pi * (t + rng.uniform(0.0, 0.08))
    t_ns = T0 + np.round(t * 1e9).astype(np.int64)
    cols = {
        "t_ns": t_ns,
        "t": t_ns * 1e-9,
        f"{KNEE}.position": 0.6 + 0.3 * np.sin(phase) + rng.normal(0, 1e-3, n),
        f"{KNEE}.velocity": 0.6 * np.pi * np.cos(phase) + rng.normal(0, 1e-2, n),
        f"{KNEE}.effort": 20 * np.cos(phase) + fault * (t > 1.2) + rng.normal(0, 0.3, n),
    }
    onset = T0 + 1_200_000_000 if fault else None
    truth = {
        "schema": "trajcheck.truth/1",
        "robot": "toy",
        "behavior": "walk",
        "scenario": scenario,
        "seed": seed,
        "steps": 2,
        "faults": [{"kind": "joint_damping", "joint": KNEE, "value": 9.0}] if fault else [],
        "sim_start_ns": T0,
        "fault_onset_ns": onset,
        "fall_start_ns": None,
        "anomalous_intervals_ns": [[onset, int(t_ns[-1])]] if fault else [],
        "recording": {},
    }
    table = pa.table(cols).replace_schema_metadata({"trajcheck.truth": json.dumps(truth)})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path


JOB = """
lake = "night/lake"
fail_on = ["anomalous"]
[ingest]
sources = ["logs/**/*.parquet", "logs/**/*.bag"]
com = false
[model]
path = "night/walk.trajcheck"
where = { scenario = "normal" }
device = "cpu"
[score]
out = "night/scores"
[report]
out = "night/report"
bootstrap = 20
"""


def work_folder(tmp_path: Path, job: str = JOB) -> Path:
    """A work folder with the job file and 7 normal toy logs."""
    for k in range(7):
        toy_log(tmp_path / "logs" / "normal" / f"walk{k}.parquet", seed=k)
    (tmp_path / "job.toml").write_text(job)
    return tmp_path


def _lines(result) -> dict[str, str]:
    return {s.name: s.line for s in result.stages}


# -- the job file ---------------------------------------------------------------------------------


def test_a_job_file_resolves_its_paths_against_the_work_folder(tmp_path: Path) -> None:
    job = parse_job(JOB, "job.toml", work=tmp_path)
    assert job.lake == tmp_path / "night" / "lake"
    assert job.state == tmp_path / "night" / "lake.ingested.json"
    assert job.model.path == tmp_path / "night" / "walk.trajcheck"
    assert job.model.where == {"scenario": "normal"}
    assert job.score.out == tmp_path / "night" / "scores"
    assert job.score.where == {}
    assert job.score.jobs is None  # the CPUs this process may use
    more = JOB.replace('out = "night/scores"', 'out = "night/scores"\njobs = 2', 1)
    assert parse_job(more, "job.toml", work=tmp_path).score.jobs == 2
    assert job.report is not None
    assert job.report.bootstrap == 20
    assert job.report.figures
    assert job.ingest.sources == ("logs/**/*.parquet", "logs/**/*.bag")
    assert job.fail_on == ("anomalous",)
    assert parse_job(JOB.replace('"night/lake"', '"/abs/lake"'), "j", work=tmp_path).lake == Path(
        "/abs/lake"
    )


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("lake =", "lakes ="), r"job\.toml: unknown key 'lakes' \(known: fail_on, ingest, lake"),
        (("device =", "devise ="), r"job\.toml \[model\]: unknown key 'devise'"),
        (("bootstrap =", "boot ="), r"job\.toml \[report\]: unknown key 'boot'"),
        (("com = false", "com = 1"), r"job\.toml \[ingest\]: com must be true or false, got 1"),
        (('["anomalous"]', '["normal"]'), r"job\.toml: fail_on must be a list of verdicts among"),
        (('out = "night/scores"', "force = true"), r"job\.toml \[score\]: out is missing"),
        (("bootstrap = 20", "bootstrap = -1"), r"\[report\]: bootstrap must be a whole number"),
        (('where = { scenario = "normal" }', "where = 3"), r"\[model\]: where must be a table"),
        (('device = "cpu"', "sample_alpha = 0"), r"\[model\]: sample_alpha must be a positive"),
        (("[score]", "[scores]"), r"job\.toml: unknown key 'scores'"),
        (("lake =", "lake = 3 #"), r"job\.toml: lake must be a path"),
        (('out = "night/scores"', 'out = "night/scores"\njobs = 0'), r"\[score\]: jobs must be"),
    ],
)
def test_a_bad_job_file_is_refused_naming_the_file_and_table(
    edit: tuple[str, str], message: str
) -> None:
    with pytest.raises(JobError, match=message):
        parse_job(JOB.replace(*edit, 1), "job.toml", work=Path("."))


def test_a_missing_score_table_and_bad_toml_are_named(tmp_path: Path) -> None:
    with pytest.raises(JobError, match=r"j\.toml: the \[score\] table is missing"):
        parse_job('lake = "l"\n[model]\npath = "m"\n', "j.toml", work=tmp_path)
    with pytest.raises(JobError, match=r"j\.toml: not valid TOML"):
        parse_job("lake = ", "j.toml", work=tmp_path)
    with pytest.raises(JobError, match=r"job 'no_such': no such file and no shipped job"):
        load_job("no_such")


def test_the_shipped_sample_job_parses_with_every_stage(tmp_path: Path) -> None:
    job = load_job("nightly", work=tmp_path)
    assert job.path.name == "nightly.toml"
    assert job.lake == tmp_path / "nightly" / "lake"
    assert job.model.where == {"scenario": "normal", "behavior": "walk"}
    assert job.report is not None
    assert job.fail_on == ("anomalous",)
    # Every table of the file is one the job reads (parse_job refuses unknown keys).
    assert set(parse_toml(job.path.read_text(), "x", JobError)) <= {
        "lake", "fail_on", "ingest", "model", "score", "report"
    }  # fmt: skip


# -- nights ---------------------------------------------------------------------------------


def test_nights_do_only_the_new_work_and_fail_on_an_anomalous_run(tmp_path: Path) -> None:
    work = work_folder(tmp_path)
    job = load_job(work / "job.toml", work=work)

    first = run_job(job)
    lines = _lines(first)
    assert lines["ingest"].startswith("ingest  7 run(s) added from 7 new or changed source(s); ")
    assert "fitted (no model file yet)" in lines["model"]
    assert "on 7 runs (scenario=normal)" in (lines["model"])
    assert lines["score"].startswith("score   scored 7 runs, skipped 0 already scored; 7 normal")
    assert lines["report"].startswith("report  0 of 7 runs anomalous, 0 unknown; wrote ")
    assert first.exit_status == 0
    assert first.failing == []
    assert first.errors == []
    record = json.loads((work / "night" / "walk.inputs.json").read_text())
    assert record["where"] == {"scenario": "normal"}
    assert len(record["train"]) == 7

    # Night 2: a faulty walk arrives; the model's training runs did not change.
    toy_log(work / "logs" / "tonight" / "bad.parquet", seed=50, scenario="knee", fault=15.0)
    second = run_job(job)
    lines = _lines(second)
    assert lines["ingest"].startswith("ingest  1 run(s) added from 1 new or changed source(s); 7 ")
    assert lines["model"].startswith("model   reused: ")
    assert lines["score"].startswith("score   scored 1 runs, skipped 7 already scored; 1 anomalous")
    assert second.exit_status == EXIT_FLAGGED
    assert [(f["name"], f["verdict"]) for f in second.failing] == [("bad.parquet", "anomalous")]

    # Night 3: nothing new; touching a file with the same bytes re-reads it, adds nothing.
    os.utime(work / "logs" / "normal" / "walk0.parquet", ns=(1, 1))
    third = run_job(job)
    d = third.as_dict()["stages"]
    assert (d["ingest"]["sources"], d["ingest"]["unchanged"], d["ingest"]["skipped"]) == (8, 7, 1)
    assert d["ingest"]["added"] == []
    assert d["model"]["fitted"] is False
    assert d["score"]["scored"] == []
    assert d["score"]["skipped"] == 8
    assert third.exit_status == EXIT_FLAGGED  # the anomalous run is still in the selection


def test_a_new_training_run_refits_and_rescores(tmp_path: Path) -> None:
    work = work_folder(tmp_path)
    job = load_job(work / "job.toml", work=work)
    run_job(job)
    toy_log(work / "logs" / "normal" / "walk7.parquet", seed=7)
    again = run_job(job)
    lines = _lines(again)
    assert "fitted (the training selection changed (+1 run(s), -0))" in lines["model"]
    assert "on 8 runs" in lines["model"]
    # A new model hash: every run is scored again by it.
    assert lines["score"].startswith("score   scored 8 runs, skipped 0 already scored")


def test_a_bad_source_is_named_and_fails_the_job_after_the_other_stages(tmp_path: Path) -> None:
    work = work_folder(tmp_path, JOB.split("[report]")[0])
    (work / "logs" / "normal" / "broken.parquet").write_bytes(b"PAR1 not parquet")
    result = run_job(load_job(work / "job.toml", work=work))
    assert [s.name for s in result.stages] == ["ingest", "model", "score"]
    assert result.exit_status == 1
    assert len(result.errors) == 1
    assert "broken.parquet" in result.errors[0]
    assert result.as_dict()["stages"]["score"]["scored"]  # the good runs were still scored


def test_a_given_model_is_used_as_is_and_must_exist(tmp_path: Path) -> None:
    work = work_folder(tmp_path, JOB.replace('where = { scenario = "normal" }\n', ""))
    with pytest.raises(JobError, match=r"walk\.trajcheck: no such model file; give \[model\]"):
        run_job(load_job(work / "job.toml", work=work))


def test_an_empty_training_selection_is_an_error_naming_the_lake(tmp_path: Path) -> None:
    work = work_folder(tmp_path, JOB.replace('scenario = "normal"', 'scenario = "none"'))
    with pytest.raises(EmptySelectionError, match=r"lake: no runs match scenario=none"):
        run_job(load_job(work / "job.toml", work=work))


# -- the command ---------------------------------------------------------------------------


def test_trajcheck_run_prints_a_line_per_stage_and_names_failing_runs(tmp_path: Path) -> None:
    work = work_folder(tmp_path)
    toy_log(work / "logs" / "tonight" / "bad.parquet", seed=50, scenario="knee", fault=15.0)
    result = runner.invoke(app, ["run", str(work / "job.toml"), "--work", str(work)])
    assert result.exit_code == EXIT_FLAGGED, result.output
    out = result.stdout.splitlines()
    assert [line.split()[0] for line in out] == ["ingest", "model", "score", "report", "status"]
    assert out[-1] == "status  policy failed (exit 3)"
    assert "Failed: 1 run(s) anomalous (fail_on anomalous):" in result.stderr
    assert "anomalous: bad.parquet (r" in result.stderr

    again = runner.invoke(app, ["run", str(work / "job.toml"), "--work", str(work), "--json"])
    assert again.exit_code == EXIT_FLAGGED
    doc = json.loads(again.stdout)
    assert doc["schema"] == "trajcheck.job/1"
    assert doc["exit_status"] == 3
    assert doc["stages"]["score"]["scored"] == []
    assert doc["stages"]["score"]["skipped"] == 8
    assert [f["name"] for f in doc["failing"]] == ["bad.parquet"]


def test_trajcheck_run_with_a_bad_job_is_one_error_line(tmp_path: Path) -> None:
    (tmp_path / "j.toml").write_text('lake = "l"\nlakes = 1\n')
    result = runner.invoke(app, ["run", str(tmp_path / "j.toml")])
    assert result.exit_code == 1
    assert result.stderr.startswith(f"Error: {tmp_path / 'j.toml'}: unknown key 'lakes'")


# -- score writes SCORES/meta.json: report needs nothing else ------------------------------------


def test_score_records_the_lake_and_model_so_report_needs_nothing_else(tmp_path: Path) -> None:
    work = work_folder(tmp_path)
    toy_log(work / "logs" / "tonight" / "bad.parquet", seed=50, scenario="knee", fault=15.0)
    lake, model, scores = work / "lake", work / "m.trajcheck", work / "S"
    ing = runner.invoke(app, ["ingest", str(work / "logs"), "--lake", str(lake), "--no-com"])
    assert ing.exit_code == 0, ing.output
    fit = runner.invoke(app, ["fit", "--lake", str(lake), "--where", "scenario=normal",
                              "--out", str(model), "--device", "cpu"])  # fmt: skip
    assert fit.exit_code == 0, fit.output
    sc = runner.invoke(app, ["score", "--model", str(model), "--lake", str(lake),
                             "--out", str(scores), "--fail-on", "anomalous"])  # fmt: skip
    assert sc.exit_code == EXIT_FLAGGED, sc.output
    assert "anomalous: bad.parquet (r" in sc.stderr
    meta = json.loads((scores / "meta.json").read_text())
    assert meta["lake"] == str(lake.absolute())
    assert meta["model"] == str(model.absolute())
    assert meta["where"] == {}
    assert meta["false_alarm_rate"] == 0.05
    assert set(meta["versions"]) == {"trajcheck", "detector_format", "lake_schema"}

    # Moved elsewhere and read with nothing but SCORES: truth, metrics and figures come back.
    moved = tmp_path / "elsewhere" / "S"
    shutil.copytree(scores, moved)
    rep = runner.invoke(app, ["report", str(moved), "--out", str(tmp_path / "R"), "--json",
                              "--bootstrap", "0"])  # fmt: skip
    assert rep.exit_code == 0, rep.output
    doc = json.loads(rep.stdout)
    assert doc["lake"] == str(lake.absolute())
    assert doc["model"] == str(model.absolute())
    assert doc["metrics"]["detection_rate"]["value"] == 1.0
    assert sorted(r["name"] for r in doc["runs"] if r["verdict"] == "anomalous") == ["bad.parquet"]
    assert any(p.suffix == ".png" for p in (tmp_path / "R" / "figures").iterdir())


# -- what a model holds, and the report's first lines --------------------------------------------


def test_info_and_the_report_header_say_what_the_model_was_fitted_on(tmp_path: Path) -> None:
    from trajcheck.core.version import tool_version

    work = work_folder(tmp_path)
    run_job(load_job(work / "job.toml", work=work))
    model = work / "night" / "walk.trajcheck"
    lines = runner.invoke(app, ["info", str(model)]).stdout.splitlines()
    rows = {line[:13].strip(): line[13:] for line in lines}
    assert rows["model"] == str(model)
    assert rows["fitted on"].startswith(
        f"7 runs (scenario=normal) of lake {work / 'night' / 'lake'}"
    )
    assert rows["training"] == ", ".join(f"walk{k}.parquet" for k in range(7))
    assert rows["channels"].startswith("3: l_leg_kny.position, l_leg_kny.velocity")
    assert rows["rates"].startswith(
        "false alarms 5 % of normal runs; per-sample tail probability 1 %"
    )
    assert rows["rule"].startswith("anomalous when a run statistic is over its threshold")
    doc = json.loads(runner.invoke(app, ["info", str(model), "--json"]).stdout)
    assert (doc["n_runs"], doc["where"], doc["groups"]) == (
        7,
        {"scenario": "normal"},
        ["l_leg_kny"],
    )
    md = (work / "night" / "report" / "report.md").read_text().splitlines()
    assert md[2].startswith(f"trajcheck {tool_version()}, report of ")
    assert md[3].startswith(
        "Model `walk.trajcheck`: fitted on 7 runs (scenario=normal), behaviour walk"
    )
    assert "3 channels in 1 groups" in md[3]
