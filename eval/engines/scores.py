"""The SCORES contract, once: the folder's layout, its schema, how it is written and read.

A SCORES folder holds

    SCORES/samples/<run_id>.parquet   run_id, t_ns, t, t_model, score, label, <group>.score
    SCORES/runs.parquet               one row per run, RUNS_SCHEMA (see `scoring.score_frame`)
    SCORES/meta.json                  optional: what wrote it (lake, model), for `trajcheck report`
    SCORES/.lock                      held (flock) by the scoring that writes the folder

Every file is written to a temporary name and renamed into place (`write_atomic`), so a crash
leaves the old files; every Parquet page carries a checksum, verified by the readers
(`core.parquet`), so a damaged file is an error naming it. A SCORES folder never lies inside a
lake, nor a lake inside it (`check_out_folder`): hive readers of the lake would read it.

Every run row records the model's hash and the run's source hash: the scoring plan
(`plan_scoring`) skips runs already scored by the same model, so a nightly job over a growing
lake does only the new work; `commit_runs` merges new rows into runs.parquet. Both
engines (`engines.local`, `engines.ray`) write through this module, so they write the same files;
`read_runs` (the engines, incremental scoring) and `read_scores_folder` (the report) read them.
"""

from __future__ import annotations

import fcntl
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from trajcheck.core import parquet
from trajcheck.core.errors import ParquetChecksumError
from trajcheck.core.files import atomic_write, write_text_atomic
from trajcheck.core.jsonio import to_json
from trajcheck.eval.detect.labels import LABELS, VERDICTS, label_codes
from trajcheck.eval.errors import (
    EmptySelectionError,
    IncompatibleModelError,
    MissingChannelsError,
    OutputFolderError,
    ReportError,
)
from trajcheck.ingest import READABLE_SCHEMA_VERSIONS, Lake
from trajcheck.ingest.layout import RUNS, SAMPLES

if TYPE_CHECKING:
    from trajcheck.eval.detect.estimator import Detector

__all__ = [
    "LOCK_FILE",
    "META_FILE",
    "RUNS_FILE",
    "RUNS_SCHEMA",
    "RUN_COLUMNS",
    "SAMPLES_DIR",
    "SAMPLE_COLUMNS",
    "LakeLike",
    "ScoreReport",
    "Scores",
    "ScoringPlan",
    "Selection",
    "as_lake",
    "check_compatible",
    "check_out_folder",
    "check_tables",
    "commit_runs",
    "derive_group_labels",
    "float32_scores",
    "lock_scores",
    "plan_scoring",
    "prepare_scoring",
    "read_meta",
    "read_runs",
    "read_scores_folder",
    "samples_file",
    "samples_table",
    "select_runs",
    "sweep_temporaries",
    "write_atomic",
    "write_meta",
    "write_samples",
    "write_samples_table",
]

#: A lake, or the path of its folder.
LakeLike = Lake | str | Path
#: A selection of the lake's runs by column values (e.g. {"scenario": "normal"}); None = all.
Selection = Mapping[str, str] | None

SAMPLES_DIR = "samples"
"""Folder of the per-sample tables, one `<run_id>.parquet` per run."""

RUNS_FILE = "runs.parquet"
"""The per-run table, one row per run."""

LOCK_FILE = ".lock"
"""Empty file whose `flock` a scoring holds (`lock_scores`); hidden, so readers skip it."""

META_FILE = "meta.json"
"""What wrote the folder (lake, model, nominal rates), for `trajcheck report`; optional."""

#: Record files read besides META_FILE, in this order (later keys win): older releases' name.
_OLD_META_FILES = ("scores.json",)

#: Sample columns every SCORES holds (per-joint `<group>.score` / `<group>.label` are optional).
SAMPLE_COLUMNS = ("run_id", "t", "score", "label")

#: Run columns every SCORES holds, a baseline's included (RUNS_SCHEMA is the detector's full row).
RUN_COLUMNS = ("run_id", "verdict", "statistic", "threshold", "first_anomaly_s", "top_channels")

#: Schema of SCORES/runs.parquet (fixed, so appends concatenate).
RUNS_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("verdict", pa.string()),
        ("statistic", pa.float64()),
        ("threshold", pa.float64()),
        ("first_anomaly_s", pa.float64()),
        ("top_channels", pa.list_(pa.string())),
        ("top_joints", pa.list_(pa.string())),  # most likely cause first (docs/method.md §7)
        ("top_joint_scores", pa.list_(pa.float64())),
        ("reason", pa.string()),  # why the verdict is unknown (missing channels, ...), or null
        ("offset_s", pa.float64()),
        ("n_samples", pa.int64()),
        ("known_fraction", pa.float64()),
        ("statistic_window", pa.float64()),
        ("threshold_window", pa.float64()),
        ("statistic_run", pa.float64()),
        ("threshold_run", pa.float64()),
        ("model_hash", pa.string()),
        ("source_sha256", pa.string()),
    ]
)


# -- writing ---------------------------------------------------------------------------------


def write_atomic(table: pa.Table, path: Path) -> None:
    """Write `table` as the Parquet file `path`, all or nothing (`core.files.atomic_write`),
    with page checksums (`core.parquet`)."""
    atomic_write(path, lambda tmp: parquet.write_table(table, tmp))


def samples_file(out: Path, run_id: str) -> Path:
    """SCORES/samples/<run_id>.parquet: where run `run_id`'s per-sample table lives."""
    return out / SAMPLES_DIR / f"{run_id}.parquet"


#: Columns of a samples file with Parquet statistics (min/max): the keys, not the scores.
_STATISTICS_COLUMNS = ("run_id", "t_ns")
#: Columns dictionary-encoded: the run's id (one value) and the sample label (three).
_DICTIONARY_COLUMNS = ("run_id", "label")
#: The sample label's dictionary, in the order of its codes.
_LABEL_TYPE = pa.dictionary(pa.int8(), pa.string())


def float32_scores(score: np.ndarray) -> np.ndarray:
    """Scores as float32, rounded so that a score over the threshold 1 stays over it (a
    float64 score in (1, 1 + 6e-8) would round to exactly 1.0): labels stay derivable."""
    s32 = np.asarray(score, dtype=np.float32)
    over = (np.asarray(score) > 1.0) & (s32 <= 1.0)
    if over.any():
        s32 = s32.copy()
        s32[over] = np.nextafter(np.float32(1.0), np.float32(2.0))
    return s32


def samples_table(
    run_id: str,
    t_ns: np.ndarray | None,
    t: np.ndarray,
    t_model: np.ndarray,
    score: np.ndarray,
    label: np.ndarray,
    group_scores: Mapping[str, np.ndarray],
) -> pa.Table:
    """One run's SCORES/samples table, lean (docs/reference.md, SCORES).

    t_ns: (N,) int64 ns, the lake's sample key (None where the input had none: the column is
    left out). t, t_model: (N,) seconds (float64). score: (N,) float64, stored float32.
    label: (N,) int8 codes into LABELS, stored as a dictionary column of the three words.
    group_scores: `<group>.score` -> (N,) float64, stored float32. The per-group labels are not
    stored: `<group>.score` > 1 is anomalous, NaN unknown (`read_scores_folder` derives them).
    """
    n = len(t)
    cols: dict[str, pa.Array] = {"run_id": pa.DictionaryArray.from_arrays(
        pa.array(np.zeros(n, np.int32)), pa.array([str(run_id)]))}  # fmt: skip
    if t_ns is not None:
        cols["t_ns"] = pa.array(np.asarray(t_ns, dtype=np.int64))
    cols["t"] = pa.array(np.asarray(t, dtype=np.float64))
    cols["t_model"] = pa.array(np.asarray(t_model, dtype=np.float64))
    cols["score"] = pa.array(float32_scores(score), from_pandas=True)
    cols["label"] = pa.DictionaryArray.from_arrays(
        pa.array(np.asarray(label, dtype=np.int8)), pa.array(list(LABELS))
    )
    for name, values in group_scores.items():
        cols[name] = pa.array(float32_scores(values), from_pandas=True)
    return pa.table(cols)


def write_samples_table(out: Path, run_id: str, table: pa.Table) -> Path:
    """Write one run's `samples_table` into SCORES `out` (atomic, checksummed; statistics and
    dictionaries only where they help a reader: `_STATISTICS_COLUMNS`, `_DICTIONARY_COLUMNS`)."""
    path = samples_file(out, run_id)
    names = set(table.column_names)
    options = {
        "write_statistics": [c for c in _STATISTICS_COLUMNS if c in names],
        "use_dictionary": [c for c in _DICTIONARY_COLUMNS if c in names],
    }
    atomic_write(path, lambda tmp: parquet.write_table(table, tmp, **options))
    return path


def write_samples(out: Path, run_id: str, samples: pd.DataFrame) -> Path:
    """Write one run's per-sample table (`score_frame`'s samples) into SCORES `out`, lean
    (`samples_table`: float32 scores, no per-group labels)."""
    groups = {c: samples[c].to_numpy(np.float64) for c in samples.columns
              if c.endswith(".score")}  # fmt: skip
    codes = samples["label"].cat.codes.to_numpy() if len(samples) else np.zeros(0, np.int8)
    table = samples_table(
        run_id,
        samples["t_ns"].to_numpy(np.int64) if "t_ns" in samples else None,
        samples["t"].to_numpy(np.float64),
        samples["t_model"].to_numpy(np.float64),
        samples["score"].to_numpy(np.float64),
        codes,
        groups,
    )
    return write_samples_table(out, run_id, table)


def derive_group_labels(frame: pd.DataFrame) -> pd.DataFrame:
    """Add `<group>.label` (categorical of LABELS) for every `<group>.score` without one, as the
    scorer labels: > 1 anomalous, NaN unknown, else normal (SCORES stores only the scores)."""
    label_type = pd.CategoricalDtype(list(LABELS))
    new = {}
    for c in frame.columns:
        if c.endswith(".score") and c[: -len(".score")] + ".label" not in frame.columns:
            codes = label_codes(frame[c].to_numpy(np.float64))
            new[c[: -len(".score")] + ".label"] = pd.Categorical.from_codes(codes, dtype=label_type)
    return frame.assign(**new) if new else frame


def write_meta(out: str | Path, meta: Mapping[str, Any]) -> Path:
    """Write SCORES/meta.json (indented JSON, `core.jsonio`), atomically; returns its path."""
    return write_text_atomic(Path(out) / META_FILE, to_json(dict(meta), indent=2))


def commit_runs(out: Path, table: pd.DataFrame, pending: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """Merge new run rows (replacing older rows of the same run) and rewrite runs.parquet.

    table: the runs table so far; pending: new rows (`score_frame`'s runs + source_sha256).
    Returns the merged table, sorted by run_id, as written (and as `read_runs` reads it back:
    RUNS_SCHEMA's columns and types). Nothing pending and runs.parquet
    already there: nothing is written.
    """
    if pending:
        new = pd.concat(list(pending), ignore_index=True)
        keep = table[~table["run_id"].isin(new["run_id"])] if not table.empty else table
        table = pd.concat([keep, new], ignore_index=True) if not keep.empty else new
    elif (out / RUNS_FILE).exists():
        return table
    table = table.sort_values("run_id", kind="stable", ignore_index=True)
    arrow = pa.Table.from_arrays(
        [
            # from_pandas: a NaN in a text column (pandas' missing value) is a null.
            pa.array(list(table[f.name]) if f.name in table else [None] * len(table),
                     type=f.type, from_pandas=True)
            for f in RUNS_SCHEMA
        ],
        schema=RUNS_SCHEMA,
    )  # fmt: skip
    write_atomic(arrow, out / RUNS_FILE)
    return arrow.to_pandas()  # what `read_runs` gives back


# -- reading ---------------------------------------------------------------------------------


def read_runs(out: str | Path) -> pd.DataFrame:
    """SCORES/runs.parquet in RUNS_SCHEMA as a DataFrame (empty, with the schema's columns, if
    there is none yet); raises ReportError where the file is not a readable runs table."""
    path = Path(out) / RUNS_FILE
    if not path.exists():
        return RUNS_SCHEMA.empty_table().to_pandas()
    try:
        return parquet.read_table(path, schema=RUNS_SCHEMA).to_pandas()
    except ParquetChecksumError:
        raise
    except (OSError, ValueError) as err:  # pyarrow's errors derive from these
        raise ReportError(f"{path}: not a SCORES runs table ({err})") from err


@dataclass
class Scores:
    """A SCORES folder read into memory: samples (run_id, t, score, label, per-joint columns),
    runs (one row per run) and whatever the detector recorded about itself in `meta`."""

    path: Path
    samples: pd.DataFrame
    runs: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)


def read_scores_folder(
    path: str | Path, *, columns: Sequence[str] | None = None, samples: bool = True
) -> Scores:
    """Read a SCORES folder, checking its layout; raises ReportError saying what is wrong.

    columns: sample columns to read besides SAMPLE_COLUMNS (None = all). samples: False reads
    only runs.parquet and the record (`Scores.samples` is then empty, with SAMPLE_COLUMNS).
    runs.parquet is read as written (a baseline's may have other columns than RUNS_SCHEMA);
    it must hold RUN_COLUMNS, and every verdict must be one of VERDICTS.
    """
    path = Path(path)
    runs_file, samples_dir = path / RUNS_FILE, path / SAMPLES_DIR
    if not path.is_dir():
        raise ReportError(f"{path}: no such SCORES folder (write one with `trajcheck score`)")
    if not runs_file.is_file():
        raise ReportError(f"{path}: {RUNS_FILE} is missing; is this a SCORES folder?")
    if samples and not samples_dir.exists():
        raise ReportError(f"{path}: {SAMPLES_DIR}/ is missing; is this a SCORES folder?")
    try:
        runs = parquet.read_table(runs_file).to_pandas()
        if samples:
            frame = _read_samples(samples_dir, columns).to_pandas()
        else:
            frame = pd.DataFrame(columns=list(SAMPLE_COLUMNS))
    except ParquetChecksumError:
        raise
    except (OSError, ValueError) as err:  # pyarrow's errors derive from these
        raise ReportError(f"{path}: cannot read the SCORES Parquet files: {err}") from err
    check_tables(path, runs, frame)
    frame = derive_group_labels(frame)
    if "label" in frame and not isinstance(frame["label"].dtype, pd.CategoricalDtype):
        frame["label"] = frame["label"].astype(pd.CategoricalDtype(list(LABELS)))
    frame["run_id"] = frame["run_id"].astype(str)
    runs["run_id"] = runs["run_id"].astype(str)
    return Scores(path=path, samples=frame, runs=runs, meta=read_meta(path))


def _read_samples(folder: Path, columns: Sequence[str] | None) -> pa.Table:
    """SCORES/samples/*.parquet as one table: columns SAMPLE_COLUMNS + `columns` (None = all).

    Files of older releases (float64 scores, per-group labels, no t_ns) and lean ones mix in one
    folder after an upgrade (runs already scored are skipped), so each file is brought to the
    lean layout before they are joined: scores float32, run_id text, per-group labels dropped
    (derived again from the scores, `derive_group_labels`, as asked for in `columns`).
    """
    want = None if columns is None else list(dict.fromkeys([*SAMPLE_COLUMNS, *columns]))
    if want is not None:  # a per-group label is read as its score
        want = list(dict.fromkeys(c[: -len(".label")] + ".score" if _is_group(c, ".label") else c
                                  for c in want))  # fmt: skip
    parts = []
    for path in sorted(folder.glob("*.parquet")):
        table = parquet.read_table(path)
        keep = [c for c in table.column_names if not _is_group(c, ".label")]
        if want is not None:
            keep = [c for c in keep if c in want]
        table = table.select(keep)
        fields = [
            pa.field(f.name, pa.float32()) if f.name == "score" or _is_group(f.name, ".score")
            else pa.field(f.name, pa.string()) if f.name == "run_id"
            else pa.field(f.name, _LABEL_TYPE) if f.name == "label"
            else f
            for f in table.schema
        ]  # fmt: skip
        parts.append(table.cast(pa.schema(fields)))
    if not parts:
        return pa.table({})  # check_tables names the missing columns
    return pa.concat_tables(parts, promote_options="permissive")


def _is_group(column: str, suffix: str) -> bool:
    """Whether `column` is a per-group `<group><suffix>` (not the sample's own score/label)."""
    return column.endswith(suffix) and column != suffix[1:]


def check_tables(path: Path, runs: pd.DataFrame, samples: pd.DataFrame) -> None:
    """Raise ReportError unless runs / samples hold RUN_COLUMNS / SAMPLE_COLUMNS and every
    verdict is one of VERDICTS. path: the SCORES folder (named in the message)."""
    for name, frame, need in (
        (RUNS_FILE, runs, RUN_COLUMNS),
        (f"{SAMPLES_DIR}/", samples, SAMPLE_COLUMNS),
    ):
        missing = [c for c in need if c not in frame.columns]
        if missing:
            raise ReportError(f"{path / name}: missing column(s) {', '.join(missing)}")
    bad = sorted(set(runs["verdict"].astype(str)) - set(VERDICTS))
    if bad:
        raise ReportError(
            f"{path / RUNS_FILE}: verdict must be one of {', '.join(VERDICTS)}; "
            f"found {', '.join(bad)}"
        )


def read_meta(path: str | Path) -> dict[str, Any]:
    """The record of whoever wrote SCORES `path` (lake, model, nominal rates): META_FILE (and an
    older release's scores.json), then runs.parquet's `trajcheck*` Parquet metadata keys."""
    path = Path(path)
    meta: dict[str, Any] = {}
    for name in (META_FILE, *_OLD_META_FILES):
        if (path / name).is_file():
            try:
                meta.update(json.loads((path / name).read_text()))
            except json.JSONDecodeError as err:
                raise ReportError(f"{path / name}: not valid JSON: {err}") from err
    runs_file = path / RUNS_FILE
    kv = (pq.read_schema(runs_file).metadata or {}) if runs_file.is_file() else {}
    for key, value in kv.items():
        k = key.decode(errors="replace")
        if k.startswith("trajcheck"):
            try:
                parsed = json.loads(value)
            except json.JSONDecodeError:
                parsed = value.decode(errors="replace")
            if isinstance(parsed, dict):
                meta.update(parsed)
            else:
                meta[k] = parsed
    return meta


# -- the scoring plan --------------------------------------------------------------------------


@dataclass
class ScoreReport:
    """What a scoring engine did: runs scored and skipped, and the whole runs table after it."""

    out: Path
    scored: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    runs: pd.DataFrame = field(default_factory=pd.DataFrame)


def as_lake(lake: LakeLike) -> Lake:
    """`lake` as a Lake (a path names the lake's folder)."""
    return lake if isinstance(lake, Lake) else Lake(lake)


def select_runs(lake: Lake, where: Mapping[str, str] | None) -> pd.DataFrame:
    """The lake's runs table rows matching `where` (e.g. {"scenario": "normal"}); raises
    EmptySelectionError where the lake is missing or nothing matches."""
    if not lake.path.is_dir():
        raise EmptySelectionError(f"{lake.path}: no such lake (run `trajcheck ingest` first)")
    runs = lake.runs(dict(where or {}))
    if runs.empty:
        sel = " ".join(f"{k}={v}" for k, v in (where or {}).items()) or "(all runs)"
        raise EmptySelectionError(f"{lake.path}: no runs match {sel}")
    return runs


def check_compatible(det: Detector, lake: Lake, runs: pd.DataFrame) -> None:
    """Raise unless the fitted `det` can score the selected `runs` of `lake`: lake schema
    versions this trajcheck reads (`READABLE_SCHEMA_VERSIONS`) and the same robot
    (IncompatibleModelError), every model channel present in every run (MissingChannelsError)."""
    readable = sorted(READABLE_SCHEMA_VERSIONS)
    if det.lake_schema_version_ is not None and det.lake_schema_version_ not in readable:
        raise IncompatibleModelError(
            f"the model was fitted on lake schema version {det.lake_schema_version_}, this "
            f"trajcheck reads versions {readable}; refit it with `trajcheck fit`"
        )
    if "schema_version" in runs:
        bad = sorted({int(v) for v in runs["schema_version"].dropna()} - set(readable))
        if bad:
            raise IncompatibleModelError(
                f"{lake.path}: runs of lake schema version {bad}, this trajcheck reads {readable}"
            )
    if det.robot_ is not None and "robot" in runs:
        other = sorted({str(r) for r in runs["robot"].dropna()} - {det.robot_})
        if other:
            raise IncompatibleModelError(
                f"the model was fitted for robot {det.robot_!r} but the selected runs in "
                f"{lake.path} are of robot(s) {other}"
            )
    for rid in runs["run_id"]:
        have = set(lake.channels([rid]))
        lacking = [c for c in det.channels_ if c not in have]
        if lacking:
            raise MissingChannelsError(
                f"{lake.path}: run {rid!r} lacks {len(lacking)} channel(s) the model was "
                f"fitted on: {', '.join(lacking[:6])}{' ...' if len(lacking) > 6 else ''}"
            )


def _is_lake(folder: Path) -> bool:
    """Whether `folder` has a lake's two tables (runs/ and samples/ folders)."""
    return (folder / RUNS).is_dir() and (folder / SAMPLES).is_dir()


def check_out_folder(lake: Lake, out: Path) -> None:
    """Raise OutputFolderError where the SCORES folder `out` is, or lies inside, a lake (the
    one scored or any other), or where the lake lies inside `out`: either would mix SCORES'
    Parquet files with the lake's and break every Hive read of the lake."""
    out_r, lake_r = out.resolve(), lake.path.resolve()
    inside = next((a for a in (out_r, *out_r.parents) if a == lake_r or _is_lake(a)), None)
    if inside is not None:
        raise OutputFolderError(
            f"{out}: the SCORES folder would be inside the lake {inside}; "
            "write it outside the lake (e.g. next to it)"
        )
    if out_r in lake_r.parents:
        raise OutputFolderError(
            f"{out}: the lake {lake.path} is inside this SCORES folder; "
            "write SCORES to a folder of its own, outside the lake"
        )


def plan_scoring(
    det: Detector, lake: Lake, out: Path, where: Mapping[str, str] | None, force: bool
) -> tuple[ScoreReport, list[str], dict[str, Any], pd.DataFrame]:
    """What a scoring engine must do: (report with the skipped runs, run ids to score,
    run_id -> source sha256, the existing SCORES/runs table).

    Selection, compatibility checks and the skip rule shared by every engine: a run is skipped
    when SCORES already has a row for it with this model's hash and the same source hash,
    unless `force`. Raises before anything is written.
    """
    check_out_folder(lake, out)
    runs = select_runs(lake, where)
    check_compatible(det, lake, runs)
    existing = read_runs(out)
    sha = dict(zip(runs["run_id"], runs.get("source_sha256", pd.Series(dtype=str)), strict=False))
    done: set[tuple[str, str, str]] = set()
    if not force and not existing.empty:
        done = {
            (r, h, s or "")
            for r, h, s in zip(
                existing["run_id"], existing["model_hash"], existing["source_sha256"], strict=True
            )
        }
    report = ScoreReport(out=out)
    todo: list[str] = []
    for rid in runs["run_id"]:
        if (rid, det.hash_, sha.get(rid) or "") in done:
            report.skipped.append(rid)
        else:
            todo.append(rid)
    return report, todo, sha, existing


@dataclass
class ScoringPlan:
    """A scoring job ready to run (`prepare_scoring`): the fitted detector, the lake, the
    SCORES folder `out`, the report (skipped runs filled in), the run ids `todo` to score in
    the lake's order, run_id -> source sha256, and the runs table already in SCORES."""

    detector: Detector
    lake: Lake
    out: Path
    report: ScoreReport
    todo: list[str]
    sha: dict[str, Any]
    existing: pd.DataFrame
    lock: IO[str] | None = field(default=None, repr=False)


def lock_scores(out: Path) -> IO[str]:
    """Hold SCORES `out`'s lock (`LOCK_FILE`, an exclusive `flock`) for one scoring; the open
    file holds it until closed, or until the process ends, however it ends. Raises
    OutputFolderError where another process is scoring into `out`."""
    fh = (out / LOCK_FILE).open("a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as err:
        fh.close()
        raise OutputFolderError(
            f"{out}: another `trajcheck score` is writing this SCORES folder; "
            "wait for it to end, or write to another folder"
        ) from err
    return fh


def sweep_temporaries(out: Path) -> int:
    """Remove the atomic writes' temporaries (`.<name>.<random>.tmp`, `core.files`) that a
    killed scoring left in SCORES `out` and its samples/; call it holding `lock_scores`, so
    that none is live. Returns how many it removed."""
    removed = 0
    for folder in (out, out / SAMPLES_DIR):
        for tmp in folder.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
            removed += 1
    return removed


def prepare_scoring(
    detector: Detector, lake: LakeLike, out: str | Path, where: Selection, force: bool
) -> ScoringPlan:
    """Every engine's first step: check `detector` is fitted, plan (`plan_scoring`: `where`
    selects the runs, `force` rescores runs already scored), create SCORES/samples/, take the
    folder's lock (`lock_scores`, held by the plan) and remove what a killed scoring left
    (`sweep_temporaries`).

    Raises (NotFittedError, OutputFolderError, EmptySelectionError, IncompatibleModelError,
    MissingChannelsError) before anything is written.
    """
    det = detector.check_fitted()
    lake, out = as_lake(lake), Path(out)
    report, todo, sha, existing = plan_scoring(det, lake, out, where, force)
    (out / SAMPLES_DIR).mkdir(parents=True, exist_ok=True)
    lock = lock_scores(out)
    sweep_temporaries(out)
    return ScoringPlan(det, lake, out, report, todo, sha, existing, lock)
