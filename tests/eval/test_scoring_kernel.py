"""The fast scorer: the fused CPU kernel, the tail table, lean SCORES, parallel runs, the GPU.

Every score of the kernel (and of the torch path with the tail table) equals the torch path with
scipy's tail probabilities, the oracle, to 1e-6; the tail table equals scipy to 1e-6 in score;
SCORES is the same bytes whatever the number of threads, lean (float32 scores, no per-group
labels, statistics only on the keys), with t_ns joining the lake, and reads back in pandas,
pyarrow and DuckDB. The same check on simulated walks is in test_detector_acceptance.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import torch
from lake_inputs import write_wide_run
from numba import njit
from scipy import special

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.detect.scoring import score_run
from trajcheck.eval.detect.tails import LOG_P_FLOOR, neg_log_sf, neg_log_sf_torch, tail_table
from trajcheck.eval.engines import scores
from trajcheck.eval.engines.local import fit_lake, score_lake
from trajcheck.ingest import Lake, ingest_paths


@pytest.fixture(scope="module")
def lake(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(16)
    src = tmp_path_factory.mktemp("src")
    for i in range(7):
        write_wide_run(src / f"normal{i}.parquet", rng, scenario="normal")
    write_wide_run(src / "fault.parquet", rng, scenario="fault", knee=25.0)
    write_wide_run(src / "nulls.parquet", rng, scenario="nulls", null_joint="r_leg_kny")
    path = tmp_path_factory.mktemp("lake") / "lake"
    ingest_paths([src], path, strict=True)
    return path


@pytest.fixture(scope="module")
def detector(lake: Path) -> Detector:
    return fit_lake(lake, where={"scenario": "normal"}, device="cpu")


def _scores(det: Detector, df: pd.DataFrame, path: str) -> tuple[np.ndarray, np.ndarray]:
    m = det.scoring_model_
    t = torch.tensor(df["t"].to_numpy())
    y = torch.tensor(df[det.channels_].to_numpy(np.float64, na_value=np.nan))
    rs = score_run(m, t, y, path=path)
    return rs.group_score, rs.channel_excess


def _same(a: np.ndarray, b: np.ndarray) -> float:
    """Max |a - b| where known; a and b must be unknown (NaN) at the same places."""
    assert (np.isnan(a) == np.isnan(b)).all(), "unknown in one and not the other"
    return float(np.nanmax(np.abs(a - b), initial=0.0))


def test_kernel_and_torch_table_paths_equal_the_oracle(detector: Detector, lake: Path) -> None:
    worst = 0.0
    lk = Lake(lake)
    for rid in lk.run_ids():
        df = lk.read_run(rid, detector.channels_)
        # Some samples with one channel missing exercise the partial Mahalanobis distance.
        df.loc[df.index[::7], detector.channels_[1]] = np.nan
        ref, ref_ex = _scores(detector, df, "reference")
        for path in ("kernel", "torch"):
            got, got_ex = _scores(detector, df, path)
            worst = max(worst, _same(ref, got), _same(ref_ex, got_ex))
        assert np.isfinite(ref).mean() > 0.3  # the comparison covers known samples
    assert worst <= 1e-6


def test_kernel_reads_every_channel_excess_over_1_and_attribution_is_unchanged(
    detector: Detector, lake: Path
) -> None:
    from trajcheck.eval.detect.attribution import alarm_rows, top_joints

    lk = Lake(lake)
    rid = lk.runs({"scenario": "fault"})["run_id"].iloc[0]
    df = lk.read_run(rid, detector.channels_)
    t = torch.tensor(df["t"].to_numpy())
    y = torch.tensor(df[detector.channels_].to_numpy(np.float64, na_value=np.nan))
    rs = score_run(detector.scoring_model_, t, y, path="kernel")
    full, above = rs.channel_excess, rs.excess.above
    assert (np.isnan(full) == np.isnan(above)).all()
    over = full > 1.0
    assert over.sum() > 100  # the knee fault puts channels past their band
    assert (above[over] == full[over]).all()  # the same values where they exceed 1
    below = np.isfinite(full) & ~over  # read off the table near 1, else 0
    assert ((above[below] == 0.0) | (above[below] == full[below])).all()
    assert (above[below] == 0.0).mean() > 0.9
    rows = alarm_rows(rs.label, rs.score, True)
    tt = df["t"].to_numpy()
    assert top_joints(above, detector.channels_, rows, tt, 3) == top_joints(
        full, detector.channels_, rows, tt, 3
    )


@njit
def _many(k: np.ndarray, m: np.ndarray, x: np.ndarray, lam0: float, tab: np.ndarray) -> np.ndarray:
    out = np.empty(m.size)
    for i in range(m.size):
        out[i] = neg_log_sf(k[i], m[i], x[i], lam0, tab)
    return out


@pytest.mark.parametrize("k", [1, 2, 3])
def test_tail_table_equals_scipy_to_1e6_in_score(k: int) -> None:
    rng = np.random.default_rng(k)
    n = 40_000
    m = np.exp(rng.uniform(np.log(0.2), np.log(1e12), n))  # m < 1 takes the exact path
    x = np.exp(rng.uniform(-12, np.log(3000), n))
    exact = np.minimum(-np.log(np.maximum(special.fdtrc(k, m, x), 1e-300)), LOG_P_FLOOR)
    table = tail_table()
    got = _many(np.full(n, k), m, x, table.lam0, table.values)
    lb = -np.log(0.01)  # the score's scale at beta = 0.01
    assert np.abs(got - exact).max() / lb <= 1e-6
    on = m >= 1.0
    kt = torch.full((int(on.sum()),), k)
    tt = neg_log_sf_torch(kt, torch.tensor(m[on]), torch.tensor(x[on]), table.torch("cpu"),
                          table.lam0).numpy()  # fmt: skip
    assert np.abs(tt - exact[on]).max() / lb <= 1e-6


def test_scores_are_the_same_bytes_whatever_the_threads(
    detector: Detector, lake: Path, tmp_path: Path
) -> None:
    one = score_lake(detector, lake, tmp_path / "one", jobs=1)
    two = score_lake(detector, lake, tmp_path / "two", jobs=2)
    assert one.scored == two.scored
    assert len(one.scored) == 9
    for name in sorted(p.name for p in (tmp_path / "one" / "samples").iterdir()):
        a = (tmp_path / "one" / "samples" / name).read_bytes()
        assert a == (tmp_path / "two" / "samples" / name).read_bytes(), name
    runs = (tmp_path / "one" / "runs.parquet").read_bytes()
    assert runs == (tmp_path / "two" / "runs.parquet").read_bytes()


def test_lean_scores_join_the_lake_and_read_everywhere(
    detector: Detector, lake: Path, tmp_path: Path
) -> None:
    out = tmp_path / "scores"
    score_lake(detector, lake, out)
    lk = Lake(lake)
    rid = lk.runs({"scenario": "fault"})["run_id"].iloc[0]
    path = scores.samples_file(out, rid)
    schema = pq.read_schema(path)
    assert str(schema.field("score").type) == "float"
    assert str(schema.field("l_leg_kny.score").type) == "float"
    assert str(schema.field("t_ns").type) == "int64"
    assert str(schema.field("label").type) == "dictionary<values=string, indices=int8, ordered=0>"
    assert not [c for c in schema.names if c.endswith(".label")]
    meta = pq.read_metadata(path).row_group(0)
    with_stats = {meta.column(i).path_in_schema for i in range(meta.num_columns)
                  if meta.column(i).is_stats_set}  # fmt: skip
    assert with_stats == {"run_id", "t_ns"}
    # The scores join the lake on the integer key, sample for sample.
    lake_df = lk.read_run(rid, detector.channels_)
    got = pd.read_parquet(path)
    joined = lake_df.merge(got, on="t_ns", suffixes=("", "_scores"))
    assert len(joined) == len(lake_df) == len(got)
    np.testing.assert_allclose(joined["t"], joined["t_scores"], atol=1e-9)
    # float32 on disk, the scorer's float64 in memory: equal to float32 rounding, same labels.
    samples, _ = detector.score(lake_df.assign(run_id=rid))
    np.testing.assert_allclose(got["score"], samples["score"], rtol=1e-6)
    back = scores.read_scores_folder(out).samples
    back = back[back["run_id"] == rid].reset_index(drop=True)
    for col in ("label", "l_leg_kny.label", "r_leg_kny.label"):
        assert (back[col].astype(str) == samples[col].astype(str)).all(), col
    assert (back["label"] == "anomalous").mean() > 0.2  # the fault is there to label
    duckdb = pytest.importorskip("duckdb")
    n, top = (
        duckdb.connect()
        .execute(f"SELECT count(*), max(score) FROM read_parquet('{out}/samples/*.parquet')")
        .fetchone()
    )
    assert n == sum(len(lk.read_run(r)) for r in lk.run_ids())
    assert top == pytest.approx(float(np.nanmax(back["score"])), rel=1e-6)


def test_float32_scores_keep_the_threshold() -> None:
    x = np.array([1.0, 1.0 + 1e-9, 0.999999999, np.nan, 7.25])
    s32 = scores.float32_scores(x)
    assert s32.dtype == np.float32
    assert list(s32 > 1) == [False, True, False, False, True]
    assert np.isnan(s32[3])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device here: GPU path untested")
def test_cuda_path_equals_the_oracle(detector: Detector, lake: Path) -> None:
    det = detector
    m = det.scoring_model_.to("cuda")
    lk = Lake(lake)
    for rid in lk.run_ids():
        df = lk.read_run(rid, det.channels_)
        t = torch.tensor(df["t"].to_numpy())
        y = torch.tensor(df[det.channels_].to_numpy(np.float64, na_value=np.nan))
        got = score_run(m, t.cuda(), y.cuda(), path="torch").group_score
        ref = score_run(det.scoring_model_, t, y, path="reference").group_score
        assert _same(ref, got) <= 1e-6
