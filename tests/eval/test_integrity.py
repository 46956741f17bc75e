"""Nothing wrong gets in, nothing silent comes out (issue 11): page checksums on SCORES and the
lake, tampered detector files refused before anything is written, SCORES never inside a lake,
runs missing a model channel `unknown` with a reason, no torch warning from `score`."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from lake_inputs import write_wide_run
from safetensors import safe_open
from safetensors.torch import save_file
from typer.testing import CliRunner, Result

from trajcheck.core import parquet
from trajcheck.core.errors import ParquetChecksumError
from trajcheck.eval.cli import app
from trajcheck.eval.engines import scores
from trajcheck.eval.engines.local import fit_lake
from trajcheck.ingest import Lake, ingest_paths

runner = CliRunner()
GONE = [f"l_leg_kny.{f}" for f in ("position", "velocity", "effort")]
CHECKSUM = "Parquet page checksum mismatch, the file was damaged after it was written"


@pytest.fixture(scope="module")
def lake(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """7 normal runs, 1 with a knee fault, 1 whose left knee never reported (all null)."""
    rng = np.random.default_rng(11)
    src = tmp_path_factory.mktemp("src")
    for i in range(7):
        write_wide_run(src / f"normal{i}.parquet", rng, scenario="normal")
    write_wide_run(src / "knee.parquet", rng, scenario="knee", knee=8.0)
    write_wide_run(src / "nojoint.parquet", rng, scenario="nojoint", null_joint="l_leg_kny")
    path = tmp_path_factory.mktemp("lake") / "lake"
    ingest_paths([src], path, strict=True, com=False)
    return path


@pytest.fixture(scope="module")
def model(lake: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("model") / "walk.safetensors"
    # Fixed rho and knots keep the fit (with leave-one-out) to seconds.
    fit_lake(lake, where={"scenario": "normal"}, out=out, device="cpu", rho=1e-3, knots=20)
    return out


def _score(model: Path, lake: Path, out: Path, *extra: str) -> Result:
    args = ["score", "--model", str(model), "--lake", str(lake), "--out", str(out)]
    return runner.invoke(app, [*args, "--device", "cpu", *extra])


def _files(folder: Path) -> dict[str, bytes]:
    """Every file under `folder` (relative name -> bytes); locks left out."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and "_locks" not in p.parts
    }


def _runs_by_id(out: Path, lake: Path) -> pd.DataFrame:
    runs = pd.read_parquet(out / scores.RUNS_FILE)
    scenario = Lake(lake).runs().set_index("run_id")["scenario"]
    return runs.assign(scenario=runs["run_id"].map(scenario)).set_index("scenario")


# -- item 3: page checksums ------------------------------------------------------------------


def test_scores_carry_page_checksums_and_are_deterministic(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        result = _score(model, lake, out)
        assert result.exit_code == 0, result.output
    written = [a / scores.RUNS_FILE, *sorted((a / scores.SAMPLES_DIR).iterdir())]
    assert len(written) == 10
    assert all(parquet.has_page_checksums(p) for p in written)
    assert _files(a) == _files(b)  # same inputs, same bytes


def test_damaged_scores_are_an_error_naming_the_file(
    model: Path, lake: Path, tmp_path: Path, flip_data_page
) -> None:
    out = tmp_path / "scores"
    assert _score(model, lake, out).exit_code == 0
    sample = sorted((out / scores.SAMPLES_DIR).iterdir())[3]
    flip_data_page(sample, column=3)  # the score column
    result = runner.invoke(app, ["report", str(out), "--out", str(tmp_path / "rep"),
                                 "--no-figures", "--bootstrap", "0"])  # fmt: skip
    assert result.exit_code == 1
    assert f"Error: {sample}: {CHECKSUM}" in result.output
    runs_file = out / scores.RUNS_FILE
    flip_data_page(runs_file, column=2, n=8)  # the statistic column
    with pytest.raises(ParquetChecksumError, match=f"^{runs_file}: {CHECKSUM}"):
        scores.read_runs(out)
    before = _files(out)
    result = _score(model, lake, out, "--force")  # reads runs.parquet before writing
    assert result.exit_code == 1
    assert f"Error: {runs_file}: {CHECKSUM}" in result.output
    assert _files(out) == before


def test_a_damaged_lake_file_stops_score_naming_it(
    model: Path, lake: Path, tmp_path: Path, flip_data_page
) -> None:
    copy = tmp_path / "lake"
    shutil.copytree(lake, copy)
    run_id = Lake(copy).runs({"scenario": "knee"})["run_id"].iloc[0]
    part = next((copy / "samples" / f"run_id={run_id}").glob("part-*.parquet"))
    assert parquet.has_page_checksums(part)
    flip_data_page(part, column=pq.read_schema(part).names.index("l_leg_kny.effort"))
    result = _score(model, copy, tmp_path / "scores")
    assert result.exit_code == 1
    assert f"Error: {part}: {CHECKSUM}" in result.output


# -- item 4: detector files ------------------------------------------------------------------


def _tampered(model: Path, folder: Path) -> list[Path]:
    """The model with a flipped tensor bit, a renamed group, an edited threshold."""
    raw = model.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    a, b = json.loads(raw[8 : 8 + n])["stats.precision"]["data_offsets"]
    bit = bytearray(raw)
    bit[8 + n + (a + b) // 2] ^= 0x10
    renamed = bytearray(raw)
    i = raw.index(b"r_leg_kny", raw.index(b"groups"))
    renamed[i + 5] = 0x7F  # the group r_leg_kny silently renamed r_leg\x7fkny
    (folder / "bit.safetensors").write_bytes(bit)
    (folder / "renamed.safetensors").write_bytes(renamed)
    with safe_open(str(model), framework="pt") as fh:
        head = json.loads(fh.metadata()["trajcheck.detector"])
        tensors = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118
    head["threshold"] = 100 * head["threshold"]
    edited = folder / "threshold.safetensors"
    save_file(tensors, str(edited), metadata={"trajcheck.detector": json.dumps(head)})
    return [folder / "bit.safetensors", folder / "renamed.safetensors", edited]


def test_a_tampered_model_is_refused_and_scores_stay_untouched(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    out = tmp_path / "scores"
    assert _score(model, lake, out).exit_code == 0
    before = _files(out)
    for bad in _tampered(model, tmp_path):
        result = _score(bad, lake, out, "--force")
        assert result.exit_code == 1, bad
        assert f"Error: {bad}: checksum does not match the contents" in result.output
        assert _files(out) == before


# -- item 6: SCORES and the lake kept apart ----------------------------------------------------


def test_scores_inside_a_lake_or_a_lake_inside_scores_is_refused(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    before = _files(lake)
    other = tmp_path / "other_lake"
    shutil.copytree(lake, other)
    inside = [lake, lake / "samples", lake / "runs", lake / "new" / "scores", other / "scores"]
    for out in inside:
        result = _score(model, lake, out)
        assert result.exit_code == 1, out
        owner = other if out.is_relative_to(other) else lake
        assert f"Error: {out}: the SCORES folder would be inside the lake {owner}" in result.output
    assert not (lake / "new").exists()
    assert not (other / "scores").exists()
    result = _score(model, lake, lake.parent)
    assert result.exit_code == 1
    assert f"Error: {lake.parent}: the lake {lake} is inside this SCORES folder" in result.output
    assert _files(lake) == before
    assert not (lake.parent / scores.RUNS_FILE).exists()


# -- item 5: a run missing a model channel ---------------------------------------------------


def test_a_run_missing_a_joint_is_unknown_with_the_reason(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    out = tmp_path / "scores"
    assert _score(model, lake, out).exit_code == 0
    assert pq.read_schema(out / scores.RUNS_FILE).field("reason").type == "string"
    by = _runs_by_id(out, lake)
    reason = (
        "channels missing in most samples: l_leg_kny.position (100 % null), "
        "l_leg_kny.velocity (100 % null), l_leg_kny.effort (100 % null)"
    )
    assert by.loc["nojoint", "verdict"] == "unknown"
    assert by.loc["nojoint", "reason"] == reason
    assert by.loc["knee", "verdict"] == "anomalous"
    assert by.loc[["normal", "knee"], "reason"].isna().all()
    # --where selects the run as before, and scores it the same way.
    alone = tmp_path / "alone"
    result = _score(model, lake, alone, "--where", "scenario=nojoint")
    assert result.exit_code == 0, result.output
    assert "scored 1 runs, skipped 0 already scored; 1 unknown" in result.output
    assert _runs_by_id(alone, lake).loc["nojoint", "reason"] == reason
    # The report's run table shows it.
    rep = tmp_path / "rep"
    result = runner.invoke(app, ["report", str(out), "--out", str(rep), "--json", "--lake",
                                 str(lake), "--no-figures", "--bootstrap", "0"])  # fmt: skip
    assert result.exit_code == 0, result.output
    rows = {r["scenario"]: r for r in json.loads(result.output)["runs"]}
    assert rows["nojoint"]["reason"] == reason
    assert rows["knee"]["reason"] is None
    assert f"| {reason} |" in (rep / "report.md").read_text()


# -- item 11: no torch warning -----------------------------------------------------------------


def test_score_prints_no_torch_warning(model: Path, lake: Path, tmp_path: Path) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = _score(model, lake, tmp_path / "scores")
    assert result.exit_code == 0, result.output
    messages = [str(w.message) for w in caught] + [result.output]
    assert not [m for m in messages if "not writable" in m or "non-writable" in m]


# -- a killed scoring's leftovers, concurrent scorings -------------------------------------------


def test_a_rerun_removes_a_killed_scorings_temporaries_under_the_lock(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    out = tmp_path / "scores"
    assert _score(model, lake, out).exit_code == 0
    clean = _files(out)
    left = [out / "samples" / ".r0.parquet.abc123.tmp", out / ".runs.parquet.x9.tmp"]
    for tmp in left:
        tmp.write_bytes(b"half a file")  # what a kill inside an atomic write leaves
    with scores.lock_scores(out):  # another scoring holds the folder
        result = _score(model, lake, out, "--force")
        assert result.exit_code == 1
        assert f"Error: {out}: another `trajcheck score` is writing this SCORES folder" in (
            result.output
        )
        assert all(tmp.exists() for tmp in left)  # a live scoring's temporaries are kept
    assert _score(model, lake, out).exit_code == 0
    assert _files(out) == clean
