"""Where things live in a lake, and the schema of its two tables.

    LAKE/samples/run_id=<id>/part-00000.parquet ...   one row per sample (Hive partition)
    LAKE/runs/<id>.parquet                            one row per run: the commit marker
    LAKE/_staging/<id>.<pid>.<random>/                one ingest's work in progress
    LAKE/_staging/run_id=<id>/                        a run's samples on their way to samples/
    LAKE/_locks/<id>.lock                             per-run commit lock (flock)
    LAKE/robots/<name>.toml, <name>.urdf              robot profiles given at ingest (profiles)

A run is in the lake when, and only when, its runs/ file exists. Under the run's lock the staged
samples are renamed to `_staging/run_id=<id>` (no reader looks there), the runs/ file is renamed
into place (the commit), and the samples folder is renamed into samples/ last: a plain Hive
reader of samples/ never sees a run that runs/ does not have. A process killed between the last
two renames leaves a committed run whose samples wait in `_staging/`; `Lake.read_run` reads them
there, and the next ingest's sweep finishes the rename.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

#: Version of the layout and of both tables' schemas; bump on any change. 2: sensor channels
#: (`trajcheck.ingest.sensors`) after com.*, and the runs/ column `labels`.
LAKE_SCHEMA_VERSION = 2
#: Versions this trajcheck reads: a version-1 runs/ file reads with `labels` null.
READABLE_SCHEMA_VERSIONS = frozenset({1, 2})

SAMPLES = "samples"
RUNS = "runs"
STAGING = "_staging"
LOCKS = "_locks"
ROBOTS = "robots"
PARTITION = "run_id"

#: Columns of runs/ (one row per run), in order. Types are fixed so files concatenate.
RUNS_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("run_key", pa.string()),  # run within a multi-run source (long Parquet), else null
        ("source_path", pa.string()),
        ("source_sha256", pa.string()),
        ("format", pa.string()),  # ros1, ros2-sqlite3, ros2-mcap, parquet-wide|long, csv-wide|long
        ("robot", pa.string()),  # profile name; "unknown" when no profile matched
        ("behavior", pa.string()),
        ("scenario", pa.string()),
        ("seed", pa.int64()),
        ("truth", pa.string()),  # ground-truth JSON, verbatim
        ("labels", pa.string()),  # JSON {key: value} given at ingest (`--set`), else null
        ("fault_onset_s", pa.float64()),  # relative to the run's first sample (t = 0)
        ("fall_start_s", pa.float64()),
        ("n_samples", pa.int64()),
        ("t_start_ns", pa.int64()),
        ("t_end_ns", pa.int64()),
        ("duration_s", pa.float64()),
        ("rate_hz_median", pa.float64()),  # 1 / median interval
        ("rate_hz_mean", pa.float64()),  # (n - 1) / duration
        ("dt_min_s", pa.float64()),
        ("dt_max_s", pa.float64()),
        ("dt_std_s", pa.float64()),
        ("n_gaps", pa.int64()),  # intervals longer than 1.5 median intervals (dropped samples)
        ("n_missing_est", pa.int64()),  # samples those gaps would hold at the median rate
        ("n_dropped", pa.int64()),  # source messages not in the lake, all reasons
        ("dropped_reasons", pa.string()),  # JSON {reason: count}
        ("n_nulled", pa.int64()),  # values turned to null (non-finite, implausible)
        ("cleaning", pa.string()),  # JSON {counter: count}, every cleaning counter
        ("timestamp_source", pa.string()),  # header.stamp | log_time | mixed | column:<name>
        ("com_frame", pa.string()),  # world | stance_foot | root_link | null (no CoM)
        ("channels", pa.string()),  # JSON list of channel columns, lake order
        ("notes", pa.string()),  # "; "-joined remarks (unknown robot, fallbacks, ...)
        ("schema_version", pa.int64()),
    ]
)


def samples_dir(lake: Path, run_id: str) -> Path:
    """LAKE/samples/run_id=<id>."""
    return lake / SAMPLES / f"{PARTITION}={run_id}"


def pending_dir(lake: Path, run_id: str) -> Path:
    """LAKE/_staging/run_id=<id>: a run's samples between the commit and their last rename."""
    return lake / STAGING / f"{PARTITION}={run_id}"


def runs_file(lake: Path, run_id: str) -> Path:
    """LAKE/runs/<id>.parquet, the run's commit marker."""
    return lake / RUNS / f"{run_id}.parquet"


def samples_schema(channels: list[str]) -> pa.Schema:
    """t_ns int64 (ns, the source timestamp), t float64 (s since first sample), channels."""
    return pa.schema(
        [("t_ns", pa.int64()), ("t", pa.float64())] + [(c, pa.float64()) for c in channels]
    )
