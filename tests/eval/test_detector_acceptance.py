"""Acceptance on simulated runs (the paper's experiments at reduced size).

Six normal runs train the detector (the fewest leave-one-run-out allows); new seeds of each
scenario are scored as recorded and degraded. Recorded at 200 Hz to keep the suite short; the
full-size numbers (10 training runs, 10-20 test runs per scenario, 1 kHz) are in the README.
With six runs the whole-run threshold is too wide to promise the verdict on the subtle mass
fault (at full size it is 10 of 10); here it must at least stand above the normal run.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines.local import fit_lake, score_lake
from trajcheck.ingest import Lake, ingest_paths
from trajcheck.simulate import load_scenario, simulate

pytestmark = pytest.mark.slow

RATE_HZ = 200.0
TRAIN = ("normal", 11, 6)
TEST = (("normal", 12, 1), ("mass_x3", 13, 1), ("knee_degraded", 14, 1), ("trip_fall", 15, 1))


def _simulate(src: Path, name: str, seed: int, runs: int) -> None:
    sc = load_scenario(name)
    sc = replace(sc, recording=replace(sc.recording, rate_hz=RATE_HZ))
    simulate(sc, runs, seed, "parquet", src / f"{name}_{seed}")


@pytest.fixture(scope="session")
def lakes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("acceptance")
    _simulate(root / "train_src", *TRAIN)
    for spec in TEST:
        _simulate(root / "test_src", *spec)
    ingest_paths([root / "train_src"], root / "train", strict=True)
    ingest_paths([root / "test_src"], root / "test", strict=True)
    return root / "train", root / "test"


@pytest.fixture(scope="session")
def detector(lakes: tuple[Path, Path]) -> Detector:
    return fit_lake(lakes[0], where={"scenario": "normal"}, device="cpu")


def _degrade(df: pd.DataFrame, how: str, rng: np.random.Generator) -> pd.DataFrame:
    t = df["t"].to_numpy()
    if how == "dropout":  # 30 % of the samples lost in bursts of 20-200 ms
        keep = np.ones(len(t), bool)
        while (~keep).mean() < 0.3:
            a = rng.uniform(0, t[-1])
            keep &= ~((t >= a) & (t < a + rng.uniform(0.02, 0.2)))
        out = df[keep]
    elif how == "shift":  # the logger started up to 0.5 s later
        out = df[t >= rng.uniform(0.3, 0.5)]
    elif how == "truncate":  # cut short by 20 %
        out = df[t <= 0.8 * t[-1]]
    elif how == "rate":  # half the rate (the full-size run goes 1 kHz -> 200 Hz)
        out = df.iloc[::2]
    else:
        raise ValueError(how)
    out = out.reset_index(drop=True)
    return out.assign(t=out["t"] - out["t"].iloc[0])


def _expectations(lake: Lake) -> pd.DataFrame:
    runs = lake.runs().set_index("run_id")
    runs["expected"] = np.where(runs["scenario"] == "normal", "normal", "anomalous")
    return runs


def _check(got: pd.DataFrame, truth: pd.DataFrame) -> None:
    table = got.join(truth[["scenario", "expected"]])
    shown = table[["scenario", "verdict", "statistic_window", "threshold_window",
                   "statistic_run", "threshold_run"]].to_string()  # fmt: skip
    strict = table[table["scenario"] != "mass_x3"]
    assert (strict["verdict"] == strict["expected"]).all(), shown
    normal = table.loc[table["scenario"] == "normal", "statistic_run"].max()
    mass = table.loc[table["scenario"] == "mass_x3", "statistic_run"]
    assert (mass > normal).all(), shown


def test_verdicts_attribution_and_fall_timing(
    detector: Detector, lakes: tuple[Path, Path], tmp_path: Path
) -> None:
    lake = Lake(lakes[1])
    truth = _expectations(lake)
    report = score_lake(detector, lake, tmp_path / "scores")
    got = report.runs.set_index("run_id")
    _check(got, truth)
    for rid, row in truth.iterrows():
        top = list(got.loc[rid, "top_channels"])
        if row["scenario"] == "knee_degraded":
            assert any(c.startswith("l_leg_") for c in top), (row["scenario"], top)
        if row["scenario"] == "trip_fall":
            # The anomaly begins at the trip's contact (the truth's fault onset), before the
            # base leaves its band (the fall start): flagged between the two, +-0.3 s.
            assert np.isfinite(row["fall_start_s"])
            first = got.loc[rid, "first_anomaly_s"]
            assert row["fault_onset_s"] - 0.3 <= first <= row["fall_start_s"] + 0.3


@pytest.mark.parametrize("how", ["dropout", "shift", "truncate", "rate"])
def test_same_verdicts_on_degraded_runs(
    detector: Detector, lakes: tuple[Path, Path], how: str
) -> None:
    lake = Lake(lakes[1])
    truth = _expectations(lake)
    rng = np.random.default_rng(17)
    frames = [
        _degrade(df.assign(run_id=rid), how, rng)
        for rid, df in lake.iter_runs(list(truth.index), columns=detector.channels_)
    ]
    _, runs = detector.score(pd.concat(frames, ignore_index=True))
    _check(runs.set_index("run_id"), truth)


def test_fused_kernel_scores_equal_the_torch_oracle(
    detector: Detector, lakes: tuple[Path, Path]
) -> None:
    """Every sample's score of the fused CPU kernel (and of the torch path with the tail table)
    equals the torch path with scipy's tail probabilities to 1e-6, on simulated walks with
    faults and a fall, as recorded and with 30 % of one knee's samples missing."""
    import torch

    from trajcheck.eval.detect.scoring import score_run

    m = detector.scoring_model_
    lake = Lake(lakes[1])
    worst, compared = 0.0, 0
    for rid in lake.run_ids():
        df = lake.read_run(rid, detector.channels_)
        knee = [c for c in detector.channels_ if c.startswith("l_leg_kny.")]
        df.loc[df.sample(frac=0.3, random_state=0).index, knee[:1]] = np.nan
        t = torch.tensor(df["t"].to_numpy())
        y = torch.tensor(df[detector.channels_].to_numpy(np.float64, na_value=np.nan))
        ref = score_run(m, t, y, path="reference")
        for path in ("kernel", "torch"):
            got = score_run(m, t, y, path=path)
            for a, b in ((ref.group_score, got.group_score),
                         (ref.channel_excess, got.channel_excess)):  # fmt: skip
                assert (np.isnan(a) == np.isnan(b)).all()
                worst = max(worst, float(np.nanmax(np.abs(a - b))))
        compared += int(np.isfinite(ref.group_score).sum())
    assert compared > 10_000
    # The 3D walker's runs: 6.2e-8 (3.3e-6 while the kernel's Newton summed in another order:
    # far from the curve Newton is ill-conditioned there and rounding grew; it now rounds as
    # projection.project does). The planar walker's runs: within 2.9e-7.
    assert worst <= 1e-6
