"""The attribution study's data: joint-level faults, normal walks and falls (docs/method.md §7).

Shared by `test_bench_attribution.py`. Every scenario is built in code from the fault table
below; runs are simulated once into a cache folder (TRAJCHECK_BENCH_ATTR_CACHE, else a
temporary one) as wide Parquet files with the base odometry, then ingested into a lake.
"""

from __future__ import annotations

import os
from pathlib import Path

from trajcheck.simulate.scenario import Fault, Scenario

#: (scenario name, fault kind, joint or link, value, the joint at fault).
FAULTS: tuple[tuple[str, str, str, float, str], ...] = (
    ("mass15_l_lleg", "link_mass_scale", "l_lleg", 1.5, "l_leg_kny"),
    ("mass3_l_lleg", "link_mass_scale", "l_lleg", 3.0, "l_leg_kny"),
    ("mass15_r_lleg", "link_mass_scale", "r_lleg", 1.5, "r_leg_kny"),
    ("mass3_r_lleg", "link_mass_scale", "r_lleg", 3.0, "r_leg_kny"),
    ("mass15_l_uleg", "link_mass_scale", "l_uleg", 1.5, "l_leg_hpy"),
    ("mass3_l_uleg", "link_mass_scale", "l_uleg", 3.0, "l_leg_hpy"),
    ("damp_l_kny", "joint_damping", "l_leg_kny", 20.0, "l_leg_kny"),
    ("fric_l_kny", "joint_friction", "l_leg_kny", 20.0, "l_leg_kny"),
    ("damp_r_aky", "joint_damping", "r_leg_aky", 4.0, "r_leg_aky"),
    ("fric_r_aky", "joint_friction", "r_leg_aky", 10.0, "r_leg_aky"),
    ("bias_l_hpy", "encoder_bias", "l_leg_hpy", 0.01, "l_leg_hpy"),
    ("bias_r_kny", "encoder_bias", "r_leg_kny", 0.03, "r_leg_kny"),
    ("gain_l_kny", "effort_gain", "l_leg_kny", 0.9, "l_leg_kny"),
    ("gain_r_hpy", "effort_gain", "r_leg_hpy", 0.7, "r_leg_hpy"),
)
#: Runs per fault (TRAJCHECK_BENCH_ATTR_RUNS overrides it, e.g. 3 on a crowded machine).
RUNS_PER_FAULT = int(os.environ.get("TRAJCHECK_BENCH_ATTR_RUNS", "5"))
#: Seeds new to this study (the other benchmarks and tests use others): the 3D walker's study
#: (docs/method.md §7.2); the planar walker's used 25001, 25002, 25100, 25003, 20 training walks.
SEED_TRAIN, SEED_HELD, SEED_FAULT, SEED_FALL = 35001, 35002, 35100, 35003
N_TRAIN, N_HELD, N_FALL = 10, 10, 5
#: The detector is fitted on the first FIT_RUNS training walks, every EVERY-th sample (1 kHz ->
#: 200 Hz, as the suite's acceptance test), to fit and score on a crowded 2-core machine.
FIT_RUNS = int(os.environ.get("TRAJCHECK_BENCH_ATTR_FIT_RUNS", "10"))
EVERY = int(os.environ.get("TRAJCHECK_BENCH_ATTR_EVERY", "5"))


def fault_scenario(name: str, kind: str, target: str, value: float) -> Scenario:
    """A six-step walk with one fault from t = 0."""
    key = "link" if kind == "link_mass_scale" else "joint"
    return Scenario(name=name, steps=6, faults=(Fault(kind=kind, value=value, **{key: target}),))


def study_sets() -> list[tuple[str, Scenario | str, int, int]]:
    """(set, scenario, runs, seed) for every batch of the study."""
    sets: list[tuple[str, Scenario | str, int, int]] = [
        ("train", "normal", N_TRAIN, SEED_TRAIN),
        ("held", "normal", N_HELD, SEED_HELD),
        ("fall", "trip_fall", N_FALL, SEED_FALL),
    ]
    for i, (name, kind, target, value, _) in enumerate(FAULTS):
        sets.append(("fault", fault_scenario(name, kind, target, value), RUNS_PER_FAULT,
                     SEED_FAULT + i))  # fmt: skip
    return sets


def simulate_study(cache: Path, jobs: int = 2) -> dict[str, list[Path]]:
    """Simulate what is not yet in `cache` (one folder per set); set -> Parquet files."""
    from trajcheck.simulate import simulate
    from trajcheck.simulate.pipeline import expected_paths
    from trajcheck.simulate.scenario import load_scenario

    out: dict[str, list[Path]] = {}
    for label, sc, runs, seed in study_sets():
        scenario = sc if isinstance(sc, Scenario) else load_scenario(sc)
        folder = cache / label
        paths = expected_paths(scenario, runs, seed, "parquet", folder)
        if not all(p.exists() for p in paths):
            paths = simulate(scenario, runs, seed, "parquet", folder, jobs=jobs)
        out.setdefault(label, []).extend(paths)
    return out


def set_of(source_path: str) -> str:
    """The study set (train, held, fall, fault) a lake run came from: its source folder."""
    return Path(source_path).parent.name


def lake_runs(lake: Path, label: str, every: int = EVERY) -> list[tuple[str, object]]:
    """(run_id, samples DataFrame) of the lake's runs of one study set, by run_id; every:
    keep every `every`-th sample (5: 1 kHz -> 200 Hz, as the suite's acceptance test)."""
    from trajcheck.ingest.lake import Lake

    lk = Lake(lake)
    runs = lk.runs()
    ids = runs.loc[runs["source_path"].map(set_of) == label, "run_id"]
    out = []
    for rid in sorted(ids):
        df = lk.read_run(rid).iloc[::every].reset_index(drop=True)
        out.append((rid, df))
    return out


#: The joints the study models (legs and back; the arms and neck barely move in the walk and
#: are left out to keep the study short on a shared machine).
STUDY_JOINT_PREFIXES = ("l_leg_", "r_leg_", "back_")


def study_channels(columns: list[str], *, residuals: bool) -> list[str]:
    """The model channels of the study: leg and back joints (with their torque residuals when
    `residuals`) and the CoM."""
    from trajcheck.eval.detect.groups import is_channel

    keep = [c for c in columns if is_channel(c) and (c.startswith(STUDY_JOINT_PREFIXES)
                                                     or c.startswith("com."))]  # fmt: skip
    return keep if residuals else [c for c in keep if not c.endswith(".residual")]


def fit_detector(
    lake: Path, path: Path, *, residuals: bool, n_train: int = FIT_RUNS, every: int = EVERY
) -> object:
    """Fit (or load from `path`) the detector on the first n_train training runs (every:
    as in `lake_runs`); without the residual channels when `residuals` is False (today's)."""
    from trajcheck.eval.detect import Detector

    if path.exists():
        return Detector.load(path)
    train = lake_runs(lake, "train", every)[:n_train]
    channels = study_channels(list(train[0][1].columns), residuals=residuals)
    det = Detector(device="cpu").fit(train, channels=channels)
    det.save(path)
    return det


def score_set(det: object, runs: list[tuple[str, object]]) -> list[dict[str, object]]:
    """Score runs: per run its SCORES row plus what attribution read (alarm rows' excess)."""
    import numpy as np
    import torch

    from trajcheck.eval.detect.attribution import alarm_rows
    from trajcheck.eval.detect.scoring import score_run

    out = []
    model = det.scoring_model_
    for rid, df in runs:
        _, row = det.score(df.assign(run_id=rid))
        r = row.iloc[0].to_dict()
        t = df["t"].to_numpy(dtype=np.float64, copy=True)
        y = df[det.channels_].to_numpy(dtype=np.float64, na_value=np.nan, copy=True)
        rs = score_run(model, torch.as_tensor(t), torch.as_tensor(y))
        rows = alarm_rows(rs.label, rs.score, r["verdict"] == "anomalous")
        r["excess"] = rs.channel_excess[rows].astype(np.float32)
        r["t_rows"] = t[rows]
        out.append(r)
    return out


def lake_truth(lake: Path) -> dict[str, dict[str, object]]:
    """run_id -> scenario and fall start (s on the run's t) from the lake's runs table."""
    from trajcheck.ingest.lake import Lake

    runs = Lake(lake).runs()
    return {
        r.run_id: {"scenario": r.scenario, "fall_start_s": r.fall_start_s}
        for r in runs.itertuples()
    }
