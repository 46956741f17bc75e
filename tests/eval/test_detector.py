"""Detector on synthetic gait-like runs: fit with the real model, score, save/load, errors."""

from __future__ import annotations

import itertools
import json
import pickle
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from scipy import optimize, stats

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.detect.model_file import FORMAT_VERSION, digest
from trajcheck.eval.errors import (
    DetectorFileError,
    MissingChannelsError,
    NotFittedError,
    TrainingDataError,
)

JOINTS = ("l_leg_kny", "r_leg_kny")
RATE = 200.0
DURATION = 3.5
FAULT_ONSET = 2.0  # behaviour time, s


def make_run(
    rng: np.random.Generator,
    run_id: str,
    *,
    duration: float = DURATION,
    rate: float = RATE,
    start: float = 0.0,
    fault: str | None = None,
) -> pd.DataFrame:
    """One run in the lake's layout: stand 0.5 s, then a 1 Hz 'gait'; behaviour time = t + start.

    Run-to-run variation: amplitude 3 %, phase 10 ms, sensor noise. fault: "knee" adds 8 N m of
    knee torque after FAULT_ONSET; "fall" makes every signal drift away after it.
    """
    n = int(duration * rate)
    t = np.arange(n) / rate + rng.normal(0, 0.05 / rate, n)
    t = np.sort(t - t[0])
    b = t + start + rng.normal(0, 0.01)
    amp = 1 + rng.normal(0, 0.03)
    walk = np.clip(b - 0.5, 0.0, 1.0)
    cols: dict[str, object] = {"run_id": run_id, "t": t, "start_s": start}
    for j, name in enumerate(JOINTS):
        phase = 2 * np.pi * b + np.pi * j
        q = 0.5 + amp * 0.4 * walk * np.sin(phase)
        qd = amp * 0.4 * walk * 2 * np.pi * np.cos(phase)
        tau = 30 * walk * np.cos(phase) + 10 * q
        after = b > FAULT_ONSET
        if fault == "knee" and name == "l_leg_kny":
            tau = tau + 8.0 * after
        if fault == "fall":
            drift = np.clip(b - FAULT_ONSET, 0, None)
            q, tau = q + 1.5 * drift**2, tau - 40 * drift
        cols[f"{name}.position"] = q + rng.normal(0, 0.002, n)
        cols[f"{name}.velocity"] = qd + rng.normal(0, 0.02, n)
        cols[f"{name}.effort"] = tau + rng.normal(0, 0.5, n)
    return pd.DataFrame(cols)


def degrade(rng: np.random.Generator, df: pd.DataFrame, how: str) -> pd.DataFrame:
    """The degradations of the acceptance criteria, on one run."""
    t = df["t"].to_numpy()
    if how == "dropout":  # ~30 % of samples lost in bursts of 50-150 ms
        keep = np.ones(len(t), bool)
        while (~keep).mean() < 0.3:
            a = rng.uniform(0, t[-1])
            keep &= ~((t >= a) & (t < a + rng.uniform(0.05, 0.15)))
        out = df[keep]
    elif how == "truncate":
        out = df[t <= 0.8 * t[-1]]
    elif how == "rate":
        out = df.iloc[:: int(RATE // 100)]
    else:
        raise ValueError(how)
    out = out.reset_index(drop=True)
    return out.assign(t=out["t"] - out["t"].iloc[0])


@pytest.fixture(scope="module")
def trained() -> Detector:
    rng = np.random.default_rng(7)
    runs = [make_run(rng, f"train{i}", start=rng.uniform(0, 0.2)) for i in range(6)]
    # A 1 % run rate, so that the four normal test runs pass with 96 % probability (at the
    # default 5 % the rule now delivers 5 %, and one of four is flagged with 19 %).
    det = Detector(device="cpu", false_alarm_rate=0.01)
    return det.fit(pd.concat(runs), robot="toy", lake_schema_version=1)


@pytest.fixture(scope="module")
def test_runs() -> dict[str, pd.DataFrame]:
    rng = np.random.default_rng(11)
    out = {}
    for i in range(4):
        out[f"normal{i}"] = make_run(rng, f"normal{i}", start=rng.uniform(0, 0.2))
        out[f"knee{i}"] = make_run(rng, f"knee{i}", start=rng.uniform(0, 0.2), fault="knee")
        out[f"fall{i}"] = make_run(rng, f"fall{i}", start=rng.uniform(0, 0.2), fault="fall")
    return out


def _verdicts(runs: pd.DataFrame) -> dict[str, str]:
    return dict(zip(runs["run_id"], runs["verdict"], strict=True))


def test_fit_records_what_it_was_fitted_on(trained: Detector) -> None:
    assert trained.run_ids_ == [f"train{i}" for i in range(6)]
    assert trained.groups_ == list(JOINTS)
    assert trained.channels_[:3] == ["l_leg_kny.position", "l_leg_kny.velocity", "l_leg_kny.effort"]
    assert trained.loo_statistics_.shape == (6, 2)  # window and whole-run statistics
    assert trained.min_runs_ == 5
    # Registration: the runs started up to 0.2 s apart.
    assert np.ptp(trained.offsets_) > 0.05
    reg = trained.fitted_on_["registration"]  # recorded in the model file (JSON header)
    assert reg["converged"]
    assert reg["change_s"] <= reg["tol_s"] == 1e-5
    assert trained.offsets_[reg["reference"]] == 0.0
    # Channels whose GCV ran to the end of its range (the spline's gcv_at_edge_), by name.
    edge = trained.fitted_on_["gcv_at_edge"]
    assert set(edge) <= set(trained.channels_)
    assert len(edge) < len(trained.channels_)


def test_rho_floor_bounds_gcv_and_is_flagged(trained: Detector) -> None:
    # docs/method.md §2.9: a floor on rho (quantised encoders); channels held at it are named.
    rng = np.random.default_rng(7)
    runs = pd.concat([make_run(rng, f"train{i}", start=rng.uniform(0, 0.2)) for i in range(6)])
    floor = float(torch.quantile(trained.rho_, 0.5))
    det = Detector(device="cpu", false_alarm_rate=0.01, rho_floor=floor).fit(runs, robot="toy")
    assert bool((det.rho_ >= floor * (1 - 1e-12)).all())
    below = (trained.rho_ < floor).nonzero().reshape(-1).tolist()
    assert below  # the floor binds somewhere: there GCV chose the floor's lattice step
    assert bool((det.rho_[below] <= floor * 10**0.25 * (1 + 1e-12)).all())
    assert {det.channels_[i] for i in below} <= set(det.fitted_on_["gcv_at_edge"])
    assert det.get_params()["rho_floor"] == floor


def test_thresholds_are_one_parametric_rule_for_the_pair(trained: Detector) -> None:
    # docs/method.md §6.3: 6 runs cannot rank 1 % (needs 99), so the parametric rule: log
    # statistics normal, Gaussian copula with their correlation, both thresholds at the one
    # predictive level with P(either exceeds) = 1 %; no margin, no Bonferroni. Written out here
    # with scipy's bivariate normal, not through calibrate_runs.
    n = trained.n_runs_
    logs = np.log(trained.loo_statistics_)
    rho = np.corrcoef(logs.T)[0, 1]
    mvn = stats.multivariate_normal([0, 0], [[1, rho], [rho, 1]])
    q = optimize.brentq(lambda x: 1 - mvn.cdf([x, x]) - 0.01, 0.5, 5.0, xtol=1e-10)
    level = stats.norm.cdf(q)
    spread = stats.t.ppf(level, n - 1) * logs.std(0, ddof=1) * np.sqrt(1 + 1 / n)
    np.testing.assert_allclose(trained.thresholds_, np.exp(logs.mean(0) + spread), rtol=1e-5)
    cal = trained.calibration_
    assert (cal.rule, cal.nominal, cal.rate, cal.runs_for_guarantee) == ("parametric", 0.01,
                                                                           0.01, 99)  # fmt: skip
    assert cal.margin == 1.0
    assert trained.threshold_ == 1.0


def test_normal_runs_pass_and_faults_are_found(
    trained: Detector, test_runs: dict[str, pd.DataFrame]
) -> None:
    samples, runs = trained.score(pd.concat(test_runs.values()))
    verdict = _verdicts(runs)
    for rid in test_runs:
        expected = "normal" if rid.startswith("normal") else "anomalous"
        assert verdict[rid] == expected, (rid, runs.set_index("run_id").loc[rid].to_dict())
    by_id = runs.set_index("run_id")
    for i in range(4):
        assert by_id.loc[f"knee{i}", "top_channels"][0] == "l_leg_kny.effort"
        # The first alarm comes within 0.3 s of the fault's onset on the run's clock.
        for kind in ("knee", "fall"):
            rid = f"{kind}{i}"
            onset = FAULT_ONSET - test_runs[rid]["start_s"].iloc[0]
            assert abs(by_id.loc[rid, "first_anomaly_s"] - onset) < 0.3, rid
    assert set(samples.columns) >= {"run_id", "t", "score", "label", "l_leg_kny.score"}
    assert list(samples["label"].cat.categories) == ["normal", "anomalous", "unknown"]
    knee = samples[samples["run_id"] == "knee0"]
    late = knee["t"] > 2.5
    assert (knee.loc[late, "l_leg_kny.label"] == "anomalous").mean() > 0.5
    assert (knee.loc[late, "r_leg_kny.label"] == "anomalous").mean() < 0.1


@pytest.mark.parametrize("how", ["dropout", "truncate", "rate", "shift"])
def test_same_verdicts_on_degraded_runs(
    trained: Detector, test_runs: dict[str, pd.DataFrame], how: str
) -> None:
    rng = np.random.default_rng(3)
    picked = ["normal0", "normal1", "knee0", "fall0"]
    if how == "shift":
        # Recording starts up to 0.5 s late: drop the first 0.45 s of the run.
        frames = []
        for rid in picked:
            df = test_runs[rid]
            df = df[df["t"] >= 0.45].reset_index(drop=True)
            frames.append(df.assign(t=df["t"] - df["t"].iloc[0]))
    else:
        frames = [degrade(rng, test_runs[rid], how) for rid in picked]
    _, runs = trained.score(pd.concat(frames))
    want = {"normal0": "normal", "normal1": "normal", "knee0": "anomalous", "fall0": "anomalous"}
    assert _verdicts(runs) == want


def test_beyond_the_training_runs_is_unknown_not_anomalous(trained: Detector) -> None:
    rng = np.random.default_rng(5)
    long = make_run(rng, "long", duration=DURATION + 1.5)
    samples, runs = trained.score(long)
    beyond = samples["t_model"] > trained.support_[1] + 0.1
    assert beyond.sum() > 100
    assert (samples.loc[beyond, "label"] == "unknown").all()
    assert samples.loc[beyond, "score"].isna().all()
    assert runs.loc[0, "verdict"] == "normal"
    # A run mostly outside the model (here: going on long after every training run) is
    # unknown, not normal.
    longer = make_run(rng, "longer", duration=2.2 * DURATION)
    _, runs = trained.score(longer)
    assert runs.loc[0, "known_fraction"] < 0.5
    assert runs.loc[0, "verdict"] == "unknown"


def test_batch_scores_equal_one_run_at_a_time(
    trained: Detector, test_runs: dict[str, pd.DataFrame]
) -> None:
    ids = ["normal2", "knee1"]
    s_all, r_all = trained.score(pd.concat([test_runs[i] for i in ids]))
    for rid in ids:
        s_one, r_one = trained.score(test_runs[rid])
        pd.testing.assert_frame_equal(
            s_all[s_all["run_id"] == rid].reset_index(drop=True), s_one.reset_index(drop=True)
        )
        assert r_all.set_index("run_id").loc[rid, "statistic"] == r_one.loc[0, "statistic"]


def _refuse_to_unpickle(*args: object, **kwargs: object) -> None:
    raise AssertionError("loading a model file must not unpickle anything")


def test_save_load_round_trip(
    tmp_path: Path, trained: Detector, test_runs, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = trained.save(tmp_path / "model.safetensors")
    # Loading goes through safetensors alone: every way to unpickle fails the test.
    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, _refuse_to_unpickle)
    monkeypatch.setattr(torch, "load", _refuse_to_unpickle)
    back = Detector.load(path, device="cpu")
    assert back.hash_ == trained.hash_
    assert back.channels_ == trained.channels_
    assert back.run_ids_ == trained.run_ids_
    assert back.robot_ == "toy"
    assert back.fitted_on_["registration"] == trained.fitted_on_["registration"]
    assert back.fitted_on_["gcv_at_edge"] == trained.fitted_on_["gcv_at_edge"]
    assert back.get_params() == trained.get_params()
    s1, r1 = trained.score(test_runs["knee2"])
    s2, r2 = back.score(test_runs["knee2"])
    pd.testing.assert_frame_equal(s1, s2)
    pd.testing.assert_frame_equal(r1, r2)


def test_model_file_is_tensors_and_a_json_header_only(tmp_path: Path, trained: Detector) -> None:
    # safetensors: 8-byte little-endian header length, a JSON header, the tensors' raw bytes.
    raw = trained.save(tmp_path / "model.safetensors").read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__")
    assert list(meta) == ["trajcheck.detector"]
    assert json.loads(meta["trajcheck.detector"])["run_ids"] == trained.run_ids_
    spans = sorted(tuple(v["data_offsets"]) for v in header.values())
    assert all(set(v) == {"dtype", "shape", "data_offsets"} for v in header.values())
    assert {v["dtype"] for v in header.values()} <= {"F64", "I64", "U8"}
    # The tensors tile the rest of the file: no byte outside a tensor.
    assert spans[0][0] == 0
    assert all(a[1] == b[0] for a, b in itertools.pairwise(spans))
    assert 8 + n + spans[-1][1] == len(raw)
    assert {"curve.value", "stats.precision", "loo_statistics"} <= set(header)


def test_scores_are_deterministic(trained: Detector, test_runs) -> None:
    a = trained.score(test_runs["fall1"])
    b = trained.score(test_runs["fall1"])
    pd.testing.assert_frame_equal(a[0], b[0])


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_scores_equal_cpu_scores(tmp_path, trained: Detector, test_runs) -> None:
    path = trained.save(tmp_path / "m.safetensors")
    gpu = Detector.load(path, device="cuda")
    df = pd.concat([test_runs["knee3"], test_runs["normal3"]])
    s_cpu, r_cpu = trained.score(df)
    s_gpu, r_gpu = gpu.score(df)
    num = [c for c in s_cpu.columns if c.endswith("score") or c == "t_model"]
    np.testing.assert_allclose(s_gpu[num].to_numpy(), s_cpu[num].to_numpy(), atol=1e-9)
    assert list(r_gpu["verdict"]) == list(r_cpu["verdict"])


# -- errors -------------------------------------------------------------------------------------


def test_unfitted_detector_says_so() -> None:
    with pytest.raises(NotFittedError, match="not fitted yet"):
        Detector().score(pd.DataFrame({"run_id": ["a"], "t": [0.0]}))
    with pytest.raises(NotFittedError, match="not fitted yet"):
        Detector().save("x.safetensors")


def test_fit_rejects_too_few_runs_and_runs_without_channels(rng: np.random.Generator) -> None:
    few = pd.concat([make_run(rng, k, duration=1.0) for k in "abcde"])
    with pytest.raises(TrainingDataError, match="at least 6 runs"):
        Detector().fit(few)
    bare = pd.DataFrame({"run_id": list("abcdef") * 3, "t": np.arange(18.0), "x": 1.0})
    with pytest.raises(TrainingDataError, match="no channel columns"):
        Detector().fit(bare)
    with pytest.raises(TrainingDataError, match="no run_id column"):
        Detector().fit(pd.DataFrame({"t": [0.0]}))
    short = pd.DataFrame({"run_id": list("abcdef"), "t": 0.0, "l_leg_kny.position": 1.0})
    with pytest.raises(TrainingDataError, match="need >= 2"):
        Detector().fit(short)


def test_scoring_runs_without_the_models_channels_fails(trained: Detector, test_runs) -> None:
    df = test_runs["normal0"].drop(columns=["r_leg_kny.effort"])
    with pytest.raises(MissingChannelsError, match=r"lack 1 column\(s\).*r_leg_kny\.effort"):
        trained.score(df)


def test_bad_model_files_are_refused(tmp_path, trained: Detector) -> None:
    with pytest.raises(DetectorFileError, match="no such model file"):
        Detector.load(tmp_path / "none.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(DetectorFileError, match="not a safetensors file"):
        Detector.load(junk)
    from safetensors.torch import save_file

    other = tmp_path / "other.safetensors"
    save_file({"x": torch.zeros(2)}, str(other), metadata={"foo": "bar"})
    with pytest.raises(DetectorFileError, match=r"without a 'trajcheck\.detector' header"):
        Detector.load(other)
    import json

    from safetensors import safe_open

    path = trained.save(tmp_path / "m.safetensors")
    with safe_open(str(path), framework="pt") as fh:
        meta = fh.metadata()
        tensors = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118
    head = json.loads(meta["trajcheck.detector"])
    head["format_version"] = FORMAT_VERSION + 1
    newer = tmp_path / "newer.safetensors"
    save_file(tensors, str(newer), metadata={"trajcheck.detector": json.dumps(head)})
    newer_msg = f"version {FORMAT_VERSION + 1}, this trajcheck reads version {FORMAT_VERSION};"
    with pytest.raises(DetectorFileError, match=newer_msg):
        Detector.load(newer)
    cov = tensors.pop("stats.cov")
    head["format_version"] = FORMAT_VERSION
    head["sha256"] = digest(tensors, head)  # a consistent file that lacks a tensor
    broken = tmp_path / "broken.safetensors"
    save_file(tensors, str(broken), metadata={"trajcheck.detector": json.dumps(head)})
    with pytest.raises(DetectorFileError, match="incomplete detector file"):
        Detector.load(broken)
    tensors["stats.cov"] = cov
    tensors["stats.tail"] = tensors["stats.tail"][:, :49].contiguous()  # a table of 1 .. 1e-6
    head["sha256"] = digest(tensors, head)
    short = tmp_path / "short.safetensors"
    save_file(tensors, str(short), metadata={"trajcheck.detector": json.dumps(head)})
    with pytest.raises(DetectorFileError, match=r"tail table of shape \(\d+, 49\), expected"):
        Detector.load(short)


def _tensor_span(raw: bytes, name: str) -> tuple[int, int]:
    """Absolute byte range of tensor `name` inside a safetensors file's bytes."""
    n = int.from_bytes(raw[:8], "little")
    a, b = json.loads(raw[8 : 8 + n])[name]["data_offsets"]
    return 8 + n + a, 8 + n + b


def _rewrite_header(src: Path, dst: Path, edit) -> Path:
    """Copy a detector file with its JSON header edited by `edit(head)`; tensors unchanged."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(src), framework="pt") as fh:
        head = json.loads(fh.metadata()["trajcheck.detector"])
        tensors = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118
    edit(head)
    save_file(tensors, str(dst), metadata={"trajcheck.detector": json.dumps(head)})
    return dst


def test_tampered_model_files_fail_the_checksum(tmp_path: Path, trained: Detector) -> None:
    path = trained.save(tmp_path / "m.safetensors")
    raw = path.read_bytes()
    assert json.loads(raw[8 : 8 + int.from_bytes(raw[:8], "little")])["__metadata__"]
    bit = bytearray(raw)
    a, b = _tensor_span(raw, "stats.precision")
    bit[(a + b) // 2] ^= 0x01  # one flipped bit in a tensor
    (tmp_path / "bit.safetensors").write_bytes(bit)
    renamed = bytearray(raw)
    i = raw.index(b"r_leg_kny", raw.index(b"groups"))
    renamed[i + 5] = 0x7F  # the group silently renamed r_leg\x7fkny; same length
    (tmp_path / "renamed.safetensors").write_bytes(renamed)
    _rewrite_header(path, tmp_path / "threshold.safetensors", lambda h: h.update(threshold=99.0))
    for name in ("bit", "renamed", "threshold"):
        bad = tmp_path / f"{name}.safetensors"
        with pytest.raises(DetectorFileError, match="checksum does not match") as err:
            Detector.load(bad)
        assert str(bad) in str(err.value)
    assert Detector.load(path).hash_ == trained.hash_  # the untouched file still loads


def test_old_version_model_files_are_refused_with_refit(tmp_path: Path, trained: Detector) -> None:
    def to_v1(head: dict) -> None:
        head["format_version"] = 1
        del head["sha256"]

    old = _rewrite_header(trained.save(tmp_path / "m.safetensors"), tmp_path / "v1.st", to_v1)
    with pytest.raises(DetectorFileError) as err:
        Detector.load(old)
    assert str(err.value) == (
        f"{old}: detector format version 1, this trajcheck reads version {FORMAT_VERSION}; "
        "refit the model with `trajcheck fit`"
    )


def test_a_run_missing_a_joint_is_unknown_with_the_reason(trained: Detector, test_runs) -> None:
    gone = [f"l_leg_kny.{f}" for f in ("position", "velocity", "effort")]
    normal = test_runs["normal1"]
    whole = normal.assign(**dict.fromkeys(gone, np.nan)).assign(run_id="whole")
    most = normal.assign(run_id="most")
    n = len(most)
    most.loc[most.index[: int(0.7 * n)], gone] = np.nan  # null in 70 % of the samples
    some = normal.assign(run_id="some")
    some.loc[some.index[: int(0.3 * n)], gone] = np.nan  # null in 30 %: still judged
    knee = test_runs["knee1"].assign(**dict.fromkeys([f"r_leg_kny.{f}" for f in ("position",
        "velocity", "effort")], np.nan))  # fmt: skip
    _, runs = trained.score(pd.concat([normal, whole, most, some, knee]))
    by_id = runs.set_index("run_id")
    # The other knee alone looks normal: no alarm, most samples known (was "normal").
    assert by_id.loc["whole", "statistic"] < 1.0
    assert by_id.loc["whole", "known_fraction"] > 0.9
    assert by_id.loc[["normal1", "some"], "verdict"].tolist() == ["normal", "normal"]
    assert by_id.loc[["normal1", "some"], "reason"].isna().all()
    assert by_id.loc["whole", "verdict"] == "unknown"
    assert by_id.loc["whole", "reason"] == (
        "channels missing in most samples: l_leg_kny.position (100 % null), "
        "l_leg_kny.velocity (100 % null), l_leg_kny.effort (100 % null)"
    )
    assert by_id.loc["most", "verdict"] == "unknown"
    assert by_id.loc["most", "reason"].startswith("channels missing in most samples: ")
    assert "l_leg_kny.effort (70 % null)" in by_id.loc["most", "reason"]
    # An alarm from the channels present still wins; the reason says what was missing.
    assert by_id.loc["knee1", "verdict"] == "anomalous"
    assert "r_leg_kny.effort (100 % null)" in by_id.loc["knee1", "reason"]
