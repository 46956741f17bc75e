"""Scoring on Ray: the lake read with Ray Data, runs scored by actors, the same SCORES layout.

    score_lake_ray(detector, "lake", "SCORES")                      # starts a local Ray
    score_lake_ray(detector, "lake", "SCORES", address="auto")      # joins an existing cluster

The pipeline is `ray.data.read_parquet(LAKE/samples)` (the selected, committed runs only) ->
`groupby("run_id").map_groups(ScoreRuns)`: the shuffle brings every run's samples together,
because the per-run statistic needs the whole run. `ScoreRuns` is a callable class, so each
actor loads the model once, on its first call (from bytes sent by the driver: workers need no
copy of the model file), checks the page checksums of the run's part files (Ray Data's reader
does not), and then calls the engine-neutral core `scoring.score_frame` on one run at a time;
Ray adds no scoring logic. The actor writes the run's
SCORES/samples/<run_id>.parquet itself (the local engine's writer) and returns only the run's
row; the driver merges the rows into SCORES/runs.parquet every `batch_runs` runs. Selection,
the compatibility checks and the skipping of runs already scored by the same model are the
local engine's, done on the driver before any work starts, so both engines write the same files.

Where the cluster has GPUs, there is one actor per GPU (`num_gpus=1`) scoring on CUDA; otherwise
one actor per CPU on CPU. The count is read from `ray.cluster_resources()`: asking for a GPU the
cluster lacks would wait forever instead of failing.

Ray is the optional extra `trajcheck[ray]`; this module imports it only when a function needs it.
"""

from __future__ import annotations

import functools
import logging
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import pandas as pd
import pyarrow as pa

from trajcheck.core import parquet
from trajcheck.core.errors import CoreError
from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.detect.model_file import to_bytes
from trajcheck.eval.detect.scoring import score_frame
from trajcheck.eval.engines.scores import (
    RUNS_SCHEMA,
    ScoreReport,
    commit_runs,
    prepare_scoring,
    write_samples,
)
from trajcheck.eval.errors import (
    EvalError,
    RayConnectError,
    RayEngineError,
    RayNotInstalledError,
    RayTimeoutError,
)
from trajcheck.ingest import Lake
from trajcheck.ingest.layout import PARTITION

__all__ = [
    "INSTALL_HINT",
    "RAY_REQUIREMENT",
    "ActorPlan",
    "RayConnectError",
    "RayEngineError",
    "RayNotInstalledError",
    "RayTimeoutError",
    "ScoreRuns",
    "import_ray",
    "plan_actors",
    "ray_session",
    "score_lake_ray",
]

RAY_REQUIREMENT = "ray[data]>=2.61"
"""What the engine needs: the requirement of pyproject.toml's `ray` extra, kept equal to it."""

INSTALL_HINT = 'pip install "trajcheck[ray]"'
"""How to install the engine's requirement, RAY_REQUIREMENT."""

#: Ray's loggers that print on the driver; quietened while the engine runs.
_RAY_LOGGERS = ("ray", "ray.data")


def import_ray() -> ModuleType:
    """The `ray` module (with Ray Data), or RayNotInstalledError saying how to install it."""
    try:
        import ray
        import ray.data  # Ray Data is a separate extra of ray
    except ImportError as err:
        raise RayNotInstalledError(
            f"the Ray engine needs Ray Data, which is not installed ({err}); install the "
            f"optional extra with `{INSTALL_HINT}` (or `pip install '{RAY_REQUIREMENT}'`)"
        ) from err
    return ray


# -- resources -------------------------------------------------------------------------------


@dataclass(frozen=True)
class ActorPlan:
    """How many scoring actors, and what each one asks Ray for.

    n_actors: pool size. num_cpus, num_gpus: resources per actor. device: torch device the
    actors score on ("cuda" or "cpu").
    """

    n_actors: int
    num_cpus: float
    num_gpus: float
    device: str


def plan_actors(
    resources: Mapping[str, float],
    n_runs: int,
    *,
    actors: int | None = None,
    device: str | None = None,
) -> ActorPlan:
    """Actor pool for `n_runs` runs on a cluster with `resources` (`ray.cluster_resources()`).

    GPUs present (and device not "cpu"): one actor per GPU, `num_gpus=1`, scoring on CUDA.
    Otherwise one actor per CPU; together they ask for all CPUs but one, which stays free for
    the read and shuffle tasks that feed them (actors holding every CPU starve their own input
    and the pipeline never finishes). Never more actors than runs. actors: pool size override.
    """
    cpus = int(resources.get("CPU", 0))
    gpus = int(resources.get("GPU", 0))
    use_gpu = gpus > 0 and (device is None or str(device).startswith("cuda"))
    if device is not None and str(device).startswith("cuda") and gpus == 0:
        raise RayEngineError(
            f"device {device!r} asked for, but the Ray cluster has no GPUs "
            f"(resources: {dict(resources)}); leave the device unset to score on CPUs"
        )
    if use_gpu:
        n = actors or gpus
        n = max(1, min(n, n_runs))
        if n > gpus:
            raise RayEngineError(f"{n} GPU actors asked for, but the Ray cluster has {gpus} GPU(s)")
        # A CPU each where the cluster has them to spare, none otherwise.
        num_cpus = 1.0 if cpus > n else 0.0
        return ActorPlan(n_actors=n, num_cpus=num_cpus, num_gpus=1.0, device=str(device or "cuda"))
    n = max(1, min(actors or max(cpus, 1), n_runs))
    # Fractions below one CPU make Ray give each actor one thread (OMP_NUM_THREADS=1), which
    # suits one run per call; a whole CPU each once there are spare CPUs for the readers.
    num_cpus = min(1.0, max(cpus - 1, 0) / n)
    return ActorPlan(n_actors=n, num_cpus=round(num_cpus, 4), num_gpus=0.0, device="cpu")


# -- the session -----------------------------------------------------------------------------


@contextmanager
def ray_session(
    address: str | None = None,
    *,
    num_cpus: int | None = None,
    object_store_memory: int | None = None,
) -> Iterator[bool]:
    """Ray for the duration of the block; yields True when it started (and will stop) it.

    An already initialised Ray (e.g. a caller's `ray.init`) is used as it is and left running.
    address: an existing cluster ("auto", "HOST:PORT", "ray://HOST:PORT"); None starts a local
    Ray on this machine (num_cpus, object_store_memory in bytes; no dashboard). Ray's own
    logging stays out of the terminal: worker output is not forwarded, loggers at WARNING.
    """
    ray = import_ray()
    if address is not None:
        _check_reachable(address)
    if ray.is_initialized():
        yield False
        return
    kwargs: dict[str, Any] = {
        "log_to_driver": False,
        "logging_level": logging.WARNING,
        "configure_logging": True,
    }
    if address is None:
        kwargs.update(
            num_cpus=num_cpus, object_store_memory=object_store_memory, include_dashboard=False
        )
    try:
        with _logger_level("ray", logging.WARNING):  # "Started a local Ray instance." etc.
            ray.init(address=address, **kwargs)
    except (ConnectionError, TimeoutError, RuntimeError, ValueError) as err:
        where = f"at {address!r}" if address else "on this machine"
        raise RayConnectError(
            f"could not start or join a Ray cluster {where}: {err}. Start one with "
            f"`ray start --head`, or leave --address out to start a local Ray"
        ) from err
    try:
        yield True
    finally:
        ray.shutdown()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast where nothing listens at HOST:PORT (ray.init would retry for minutes)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():  # "auto", or a form Ray resolves itself
        return
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise RayConnectError(
            f"no Ray cluster answers at {address!r} ({err}); start one there with "
            f"`ray start --head`, or leave --address out to start a local Ray"
        ) from err


@contextmanager
def _logger_level(name: str, level: int) -> Iterator[None]:
    """Logger `name` at `level` or above inside the block."""
    logger = logging.getLogger(name)
    saved = logger.level
    logger.setLevel(max(level, logger.getEffectiveLevel()))
    try:
        yield
    finally:
        logger.setLevel(saved)


@contextmanager
def _quiet() -> Iterator[None]:
    """Ray Data without progress bars and INFO lines on the driver, restored afterwards."""
    from ray.data import DataContext

    ctx = DataContext.get_current()
    saved = (ctx.enable_progress_bars, ctx.enable_operator_progress_bars)
    levels = {name: logging.getLogger(name).level for name in _RAY_LOGGERS}
    ctx.enable_progress_bars = ctx.enable_operator_progress_bars = False
    for name in _RAY_LOGGERS:
        logging.getLogger(name).setLevel(logging.ERROR)
    try:
        yield
    finally:
        ctx.enable_progress_bars, ctx.enable_operator_progress_bars = saved
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


# -- the actor -------------------------------------------------------------------------------


class ScoreRuns:
    """Ray Data callable class: the model loaded once per actor, one run scored per call.

    model: the detector file's bytes (`model_file.to_bytes`); model_hash: its SHA-256, checked
    after loading. device: torch device. out: the SCORES folder (visible to every node).
    """

    def __init__(self, model: bytes, model_hash: str, device: str, out: str) -> None:
        self._model, self._hash, self._device = model, model_hash, device
        self._detector: Detector | None = None
        self.out = Path(out)

    @property
    def detector(self) -> Detector:
        """The model, loaded on first use. (Not in __init__: Ray reports an error raised while
        an actor is created only as text, one raised in a call as the exception itself, which
        the driver turns back into trajcheck's error.)"""
        if self._detector is None:
            # Through the model file format, as from disk: no pickle.
            with tempfile.TemporaryDirectory(prefix="trajcheck-ray-") as tmp:
                path = Path(tmp) / "model.safetensors"
                path.write_bytes(self._model)
                det = Detector.load(path, device=self._device)
            if det.hash_ != self._hash:
                raise RayEngineError(
                    f"the model loaded on a Ray worker has hash {det.hash_}, the driver's has "
                    f"{self._hash}: the worker's trajcheck differs from the driver's"
                )
            self._detector = det
        return self._detector

    def __call__(self, group: pd.DataFrame) -> pa.Table:
        """One run's samples (any row order) -> its SCORES row; writes its samples file."""
        # The local engine reads a run's part files in name order and sorts by t (stable);
        # the shuffle keeps each file's row order, so sorting by (t, file) gives the same rows
        # in the same order even where samples share a stamp.
        group = group.sort_values(["t", "path"], kind="stable", ignore_index=True)
        self._verify(group["path"].unique())
        samples, runs = score_frame(self.detector, group.drop(columns="path"))
        for rid in runs["run_id"]:
            part = samples[samples["run_id"] == rid] if len(runs) > 1 else samples
            write_samples(self.out, rid, part)
        return _runs_table(runs)

    def _verify(self, paths: Any) -> None:
        """Read the run's part files with their page checksums checked (`core.parquet`): Ray
        Data's own Parquet reader leaves them unchecked. Raises ParquetChecksumError naming
        the file. paths: the part files Ray read, from its `path` column."""
        columns = ["t_ns", "t", *self.detector.channels_]
        for path in paths:
            parquet.read_table(str(path), columns=columns)


# -- scoring ---------------------------------------------------------------------------------


def score_lake_ray(
    detector: Detector,
    lake: Lake | str | Path,
    out: str | Path,
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    object_store_memory: int | None = None,
    actors: int | None = None,
    device: str | None = None,
    timeout_s: float | None = None,
    where: Mapping[str, str] | None = None,
    force: bool = False,
    batch_runs: int = 8,
    progress: Callable[[str, int, int], None] | None = None,
) -> ScoreReport:
    """Score the lake's runs matching `where` into SCORES `out` on Ray; see the module doc.

    Same arguments and result as `engines.local.score_lake`, plus: address (None = start a
    local Ray, or use the one already initialised), num_cpus and object_store_memory (bytes)
    of a local Ray, actors (pool size; default from the cluster's resources), device (default
    "cuda" where the cluster has GPUs, else "cpu"), timeout_s (the whole scoring, seconds;
    RayTimeoutError past it). The lake and `out` must be on a filesystem every node sees.
    """
    plan = prepare_scoring(detector, lake, out, where, force)
    det, lake, out, report = plan.detector, plan.lake, plan.out, plan.report
    todo, sha, existing = plan.todo, plan.sha, plan.existing
    if not todo:  # nothing to do: no cluster needed
        report.runs = commit_runs(out, existing, [])
        return report
    ray = import_ray()
    result: dict[str, Any] = {}
    worker: threading.Thread | None = None
    started = False
    # Quiet first, so that Ray's shutdown (on a timeout, amid the pipeline) is quiet too.
    with _quiet():
        try:
            session = ray_session(
                address, num_cpus=num_cpus, object_store_memory=object_store_memory
            )
            with session as started:
                plan = plan_actors(ray.cluster_resources(), len(todo), actors=actors, device=device)
                # Workers have their own working directory: they get absolute paths.
                ds = _pipeline(ray, det, Lake(lake.path.resolve()), out.resolve(), todo, plan)
                worker = threading.Thread(
                    target=_collect,
                    args=(ds, out, existing, sha, report, len(todo), batch_runs, progress, result),
                    name="trajcheck-ray-collect",
                    daemon=True,
                )
                start = time.monotonic()
                worker.start()
                worker.join(timeout_s)
                if worker.is_alive():
                    result["stop"] = True
                    raise RayTimeoutError(
                        f"scoring {len(todo)} runs of {lake.path} on Ray did not finish within "
                        f"{timeout_s:g} s ({time.monotonic() - start:.0f} s elapsed); the "
                        f"{result.get('committed', 0)} runs committed to {out} stay, a rerun "
                        f"skips them",
                        running=None if started else worker,
                    )
        finally:
            if started and worker is not None and worker.is_alive():
                # Our Ray is gone: the pipeline fails at once; let it, while Ray is quiet.
                worker.join(10.0)
    if "error" in result:
        err = result["error"]
        raise _user_error(err) from err
    # Arrival order is Ray's; report in the lake's order, as the local engine does.
    rank = {rid: i for i, rid in enumerate(todo)}
    report.scored.sort(key=rank.__getitem__)
    report.runs = result["table"]
    return report


def _user_error(err: BaseException) -> BaseException:
    """The trajcheck error inside Ray's wrappers (RayTaskError, UserCodeException), if any."""
    seen: set[int] = set()
    stack: list[BaseException | None] = [err]
    while stack:
        e = stack.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        # Ray re-raises a worker's exception as a class derived from both RayTaskError and the
        # original; the plain original sits in `.cause`.
        if isinstance(e, EvalError | CoreError) and "RayTaskError" not in type(e).__name__:
            return e
        stack.extend([getattr(e, "cause", None), e.__cause__, e.__context__])
    return err


def _pipeline(
    ray: ModuleType, det: Detector, lake: Lake, out: Path, todo: list[str], plan: ActorPlan
) -> Any:
    """The Ray Data pipeline over the runs `todo` (lazy: nothing runs until it is consumed)."""
    from ray.data import ActorPoolStrategy, DataContext
    from ray.data.datasource import Partitioning, PathPartitionFilter

    base = str(lake.samples_path.resolve())  # absolute: the actors read the files by path
    # Only the committed runs asked for: a run's samples folder exists a moment before its
    # runs/ marker, so reading LAKE/samples whole could see a run still being ingested. (One
    # root and a filter rather than one path per run: Ray lists many paths in threads that
    # race on an optional fsspec import.)
    keep = PathPartitionFilter.of(
        filter_fn=functools.partial(_wanted, frozenset(todo)), style="hive", base_dir=base
    )
    partitioning = Partitioning("hive", base_dir=base, field_types={PARTITION: str})
    ds = ray.data.read_parquet(
        base, partitioning=partitioning, partition_filter=keep, include_paths=True
    )
    ds = ds.select_columns([PARTITION, "path", "t_ns", "t", *det.channels_])  # t_ns: SCORES key
    # About one run per shuffle partition (memory holds a partition), within Ray's default.
    n_parts = max(1, min(len(todo), DataContext.get_current().default_hash_shuffle_parallelism))
    return ds.groupby(PARTITION, num_partitions=n_parts).map_groups(
        ScoreRuns,
        fn_constructor_args=(to_bytes(det), det.hash_, plan.device, str(out)),
        compute=ActorPoolStrategy(size=plan.n_actors),
        batch_format="pandas",
        num_cpus=plan.num_cpus,
        num_gpus=plan.num_gpus,
        # Ray would restart a lost actor from constructor arguments kept in the object store,
        # which it cannot promise (and says so on stderr); a lost actor fails the run instead,
        # and a rerun skips the runs already committed.
        max_restarts=0,
    )


def _wanted(run_ids: frozenset[str], partition: Mapping[str, str]) -> bool:
    return partition.get(PARTITION) in run_ids


def _runs_table(runs: pd.DataFrame) -> pa.Table:
    """Run rows with SCORES' column types, which Ray keeps (it would type an all-NaN column
    as null and drop its float type)."""
    fields = [
        RUNS_SCHEMA.field(c)
        if c in RUNS_SCHEMA.names
        else pa.Schema.from_pandas(runs[[c]], preserve_index=False).field(c)
        for c in runs.columns
    ]
    return pa.Table.from_pandas(runs, schema=pa.schema(fields), preserve_index=False)


def _rows(batch: pa.Table) -> pd.DataFrame:
    """Run rows as the local engine holds them: lists as lists, missing floats as NaN."""
    rows = batch.to_pandas()
    for name, typ in zip(batch.column_names, batch.schema.types, strict=True):
        if pa.types.is_list(typ) or pa.types.is_large_list(typ):
            rows[name] = [None if v is None else list(v) for v in rows[name]]
    return rows


def _collect(
    ds: Any,
    out: Path,
    existing: pd.DataFrame,
    sha: Mapping[str, Any],
    report: ScoreReport,
    total: int,
    batch_runs: int,
    progress: Callable[[str, int, int], None] | None,
    result: dict[str, Any],
) -> None:
    """Consume the pipeline: run rows as they come, runs.parquet every `batch_runs` runs."""
    try:
        table, pending = existing, []
        for batch in ds.iter_batches(batch_format="pyarrow", batch_size=None):
            rows = _rows(batch)
            for rid in rows["run_id"]:
                report.scored.append(rid)
                if progress is not None:
                    progress(rid, len(report.scored), total)
            pending.append(rows.assign(source_sha256=[sha.get(r) for r in rows["run_id"]]))
            if sum(len(p) for p in pending) >= batch_runs:
                table, pending = commit_runs(out, table, pending), []
                result["committed"] = len(report.scored)
            if result.get("stop"):
                return
        result["table"] = commit_runs(out, table, pending)
    except BaseException as err:  # handed to the caller's thread
        result["error"] = err
