"""The Ray engine: the same SCORES as the local engine, on one local Ray of 2 CPUs.

The Ray is started once for the module (through the engine's own `ray_session`, as
`trajcheck score --engine ray` without --address does): 2 CPUs, no dashboard, a 200 MB object
store, and a timeout on every scoring call; it is shut down when the module's tests end.
"""

from __future__ import annotations

import filecmp
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from lake_inputs import write_wide_run

ray = pytest.importorskip(
    "ray", reason="the Ray engine needs the extra: pip install trajcheck[ray]"
)

from trajcheck.core.errors import ParquetChecksumError  # noqa: E402 (after the importorskip)
from trajcheck.eval.detect.estimator import Detector  # noqa: E402
from trajcheck.eval.detect.model_file import to_bytes  # noqa: E402
from trajcheck.eval.engines import ray as engine_ray  # noqa: E402
from trajcheck.eval.engines.local import fit_lake, score_lake  # noqa: E402
from trajcheck.eval.errors import (  # noqa: E402
    DetectorFileError,
    RayConnectError,
    RayEngineError,
    RayNotInstalledError,
    RayTimeoutError,
)
from trajcheck.ingest import Lake, ingest_paths  # noqa: E402

# Ray Data's own deprecation notices (its DataContext copies deprecated fields).
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning:ray.*")

OBJECT_STORE = 200 * 2**20  # bytes
TIMEOUT_S = 180.0  # each scoring call; a hung pipeline fails the test instead of the suite
N_NORMAL = 6  # the detector's minimum for leave-one-run-out with 3 channels per joint


@pytest.fixture(scope="module")
def lake(tmp_path_factory: pytest.TempPathFactory) -> Lake:
    """6 normal runs, 1 with a knee fault, 1 with an extra joint; every run in 4 part files."""
    rng = np.random.default_rng(20131221)
    src = tmp_path_factory.mktemp("src")
    for i in range(N_NORMAL):
        write_wide_run(src / f"normal{i}.parquet", rng, scenario="normal")
    write_wide_run(src / "knee.parquet", rng, scenario="knee", knee=8.0)
    write_wide_run(src / "neck.parquet", rng, scenario="neck", extra=True)
    path = tmp_path_factory.mktemp("lake") / "lake"
    # Small pieces: a run spans several files, which Ray reads as separate blocks.
    ingest_paths([src], path, strict=True, com=False, rows_per_piece=64)
    return Lake(path)


@pytest.fixture(scope="module")
def detector(lake: Lake) -> Detector:
    # Fixed rho and knots keep the fit (7 fits with leave-one-out) to seconds.
    return fit_lake(lake, where={"scenario": "normal"}, device="cpu", rho=1e-3, knots=20)


def _run_id(lake: Lake, scenario: str) -> str:
    return str(lake.runs({"scenario": scenario})["run_id"].iloc[0])


# -- without a cluster -----------------------------------------------------------------------


def test_cpu_cluster_gets_one_actor_per_cpu_leaving_one_cpu_to_the_readers() -> None:
    plan = engine_ray.plan_actors({"CPU": 2.0, "memory": 1e9}, n_runs=8)
    assert (plan.n_actors, plan.num_cpus, plan.num_gpus, plan.device) == (2, 0.5, 0.0, "cpu")
    plan = engine_ray.plan_actors({"CPU": 16.0}, n_runs=100)
    assert (plan.n_actors, plan.num_cpus) == (16, 0.9375)
    # Never more actors than runs; with CPUs to spare each actor gets a whole one.
    plan = engine_ray.plan_actors({"CPU": 16.0}, n_runs=3)
    assert (plan.n_actors, plan.num_cpus) == (3, 1.0)
    assert engine_ray.plan_actors({"CPU": 1.0}, n_runs=5).num_cpus == 0.0
    assert engine_ray.plan_actors({"CPU": 8.0}, n_runs=50, actors=3).n_actors == 3


def test_gpu_cluster_gets_one_actor_per_gpu_on_cuda() -> None:
    plan = engine_ray.plan_actors({"CPU": 32.0, "GPU": 4.0}, n_runs=100)
    assert (plan.n_actors, plan.num_cpus, plan.num_gpus, plan.device) == (4, 1.0, 1.0, "cuda")
    assert engine_ray.plan_actors({"CPU": 32.0, "GPU": 4.0}, n_runs=2).n_actors == 2
    # device="cpu" keeps the GPUs free.
    plan = engine_ray.plan_actors({"CPU": 32.0, "GPU": 4.0}, n_runs=100, device="cpu")
    assert (plan.num_gpus, plan.device, plan.n_actors) == (0.0, "cpu", 32)


def test_gpu_requests_the_cluster_cannot_meet_fail_instead_of_waiting() -> None:
    with pytest.raises(
        RayEngineError, match=r"device 'cuda' asked for, but the Ray cluster has no"
    ):
        engine_ray.plan_actors({"CPU": 8.0}, n_runs=4, device="cuda")
    with pytest.raises(RayEngineError, match=r"3 GPU actors asked for, but the Ray cluster has 2"):
        engine_ray.plan_actors({"CPU": 8.0, "GPU": 2.0}, n_runs=4, actors=3)


def test_the_old_module_path_is_the_ray_engine() -> None:
    from trajcheck.eval import engine_ray as old

    assert old is engine_ray


def test_without_ray_the_engine_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` sees without the extra
    with pytest.raises(RayNotInstalledError, match=r'pip install "trajcheck\[ray\]"'):
        engine_ray.import_ray()


def test_no_cluster_at_the_address_fails_at_once() -> None:
    with (
        pytest.raises(RayConnectError, match=r"no Ray cluster answers at '127.0.0.1:1'"),
        engine_ray.ray_session("127.0.0.1:1"),
    ):
        pass


def test_a_worker_with_another_model_refuses_to_score(tmp_path: Path, detector: Detector) -> None:
    actor = engine_ray.ScoreRuns(to_bytes(detector), "0" * 64, "cpu", str(tmp_path))
    with pytest.raises(RayEngineError, match=r"the model loaded on a Ray worker has hash"):
        actor.detector  # noqa: B018 (loading is the point)


# -- on the local Ray ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    with engine_ray.ray_session(num_cpus=2, object_store_memory=OBJECT_STORE):
        yield


@pytest.fixture(scope="module")
def both(
    lake: Lake, detector: Detector, local_ray: None, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, object]:
    """The lake scored by each engine into its own SCORES folder."""
    root = tmp_path_factory.mktemp("scores")
    local = score_lake(detector, lake, root / "local")
    calls: list[tuple[str, int, int]] = []
    on_ray = engine_ray.score_lake_ray(
        detector,
        lake,
        root / "ray",
        timeout_s=TIMEOUT_S,
        batch_runs=3,
        progress=lambda rid, done, total: calls.append((rid, done, total)),
    )
    return {"local": local, "ray": on_ray, "root": root, "progress": calls}


def test_ray_writes_the_same_scores_as_the_local_engine(lake: Lake, both: dict) -> None:
    parts = [len(list(p.glob("part-*.parquet"))) for p in lake.samples_path.iterdir()]
    assert min(parts) >= 2  # the runs really come in several files
    local, on_ray, root = both["local"], both["ray"], both["root"]
    assert on_ray.scored == local.scored == lake.run_ids()
    names = sorted(p.name for p in (root / "local" / "samples").iterdir())
    assert names == sorted(p.name for p in (root / "ray" / "samples").iterdir())
    assert len(names) == N_NORMAL + 2
    # Byte for byte: every run's samples and the runs table.
    for name in names:
        assert filecmp.cmp(root / "local/samples" / name, root / "ray/samples" / name, False), name
    assert filecmp.cmp(root / "local/runs.parquet", root / "ray/runs.parquet", shallow=False)
    assert on_ray.runs.equals(local.runs)
    verdict = dict(zip(on_ray.runs["run_id"], on_ray.runs["verdict"], strict=True))
    assert verdict[_run_id(lake, "knee")] == "anomalous"
    # One progress call per run, in completion order.
    assert [(d, t) for _, d, t in both["progress"]] == [(i, 8) for i in range(1, 9)]
    assert sorted(rid for rid, _, _ in both["progress"]) == lake.run_ids()


def test_a_rerun_skips_the_runs_scored_by_the_same_model(
    lake: Lake, detector: Detector, both: dict, tmp_path: Path
) -> None:
    out = tmp_path / "scores"
    shutil.copytree(both["root"] / "ray", out)
    again = engine_ray.score_lake_ray(detector, lake, out, timeout_s=TIMEOUT_S)  # needs no pipeline
    assert (again.scored, again.skipped) == ([], lake.run_ids())
    assert filecmp.cmp(out / "runs.parquet", both["root"] / "local" / "runs.parquet", False)


def test_errors_raised_on_workers_come_back_as_trajcheck_errors(
    lake: Lake, detector: Detector, local_ray: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The actors get a model file they cannot read: its error crosses Ray as itself.
    monkeypatch.setattr(engine_ray, "to_bytes", lambda det: b"not a model")
    with pytest.raises(DetectorFileError, match=r"model\.safetensors: not a safetensors file"):
        engine_ray.score_lake_ray(
            detector, lake, tmp_path / "scores", where={"scenario": "knee"}, timeout_s=TIMEOUT_S
        )


def test_past_the_timeout_it_raises_and_keeps_what_was_committed(
    lake: Lake, detector: Detector, both: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # a relative SCORES path, as on the command line
    out = Path("scores")
    shutil.copytree(both["root"] / "ray", out)
    knee = out / "samples" / f"{_run_id(lake, 'knee')}.parquet"
    knee.unlink()
    with pytest.raises(RayTimeoutError, match=r"did not finish within 0\.01 s") as info:
        engine_ray.score_lake_ray(
            detector, lake, out, where={"scenario": "knee"}, force=True, timeout_s=0.01
        )
    # On a Ray it did not start, the engine leaves the pipeline to end on its own.
    running = info.value.running
    assert running is not None
    running.join(TIMEOUT_S)
    assert not running.is_alive()
    # force rescored the run (its samples are back, the same bytes), but past the timeout no
    # row is committed: runs.parquet is the one from before.
    assert filecmp.cmp(knee, both["root"] / "local" / "samples" / knee.name, shallow=False)
    assert filecmp.cmp(out / "runs.parquet", both["root"] / "local" / "runs.parquet", False)


def test_a_damaged_lake_file_is_named_by_the_ray_engine(
    lake: Lake, detector: Detector, local_ray: None, tmp_path: Path, flip_data_page
) -> None:
    copy = tmp_path / "lake"
    shutil.copytree(lake.path, copy)
    knee = _run_id(lake, "knee")
    part = sorted((copy / "samples" / f"run_id={knee}").glob("part-*.parquet"))[1]
    flip_data_page(part, column=pq.read_schema(part).names.index("l_leg_kny.effort"))
    with pytest.raises(ParquetChecksumError, match=f"^{part}: Parquet page checksum mismatch"):
        engine_ray.score_lake_ray(
            detector, copy, tmp_path / "scores", where={"scenario": "knee"}, timeout_s=TIMEOUT_S
        )
