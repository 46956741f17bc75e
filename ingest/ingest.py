"""`ingest_paths`: sources -> runs committed to a lake, one file's failure never another's."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trajcheck.ingest import com as com_mod
from trajcheck.ingest import dynamics
from trajcheck.ingest.bag import BagRun, BagTopics
from trajcheck.ingest.channels import Piece, lake_channels
from trajcheck.ingest.clean import null_invalid, sort_dedupe
from trajcheck.ingest.csv_source import CsvSource
from trajcheck.ingest.errors import (
    IngestError,
    LakeError,
    LakeWriteError,
    NoProfileError,
    SourceError,
)
from trajcheck.ingest.labels import apply_labels, check_labels
from trajcheck.ingest.lake import Lake
from trajcheck.ingest.layout import runs_file
from trajcheck.ingest.parquet_source import ParquetMapping, ParquetSource
from trajcheck.ingest.profiles import RobotProfile, ingest_profile
from trajcheck.ingest.runs_row import (
    make_run_id,
    rate_stats,
    schema_version,
    split_counts,
    truth_fields,
)
from trajcheck.ingest.sources import CSV, PARQUET, Source, discover
from trajcheck.ingest.writer import CommitHook, RunWriter, no_hook, sweep

#: progress(done, total, path): called after each source.
Progress = Callable[[int, int, Path], None]

ADDED = "added"
SKIPPED = "skipped"
FAILED = "failed"
NOT_FOLLOWED = "not followed"


@dataclass
class SourceResult:
    """What happened to one source: added / skipped (already in the lake) / failed, or a
    symbolic link out of the named folder that was not followed (`error` says where it leads)."""

    path: Path
    status: str
    run_ids: list[str] = field(default_factory=list)
    n_samples: int = 0
    error: str | None = None


@dataclass
class IngestReport:
    """Per-source outcomes of one `ingest_paths` call."""

    results: list[SourceResult] = field(default_factory=list)

    def _with(self, status: str) -> list[SourceResult]:
        return [r for r in self.results if r.status == status]

    @property
    def added(self) -> list[SourceResult]:
        """Sources whose runs were added."""
        return self._with(ADDED)

    @property
    def skipped(self) -> list[SourceResult]:
        """Sources already in the lake (same content hash)."""
        return self._with(SKIPPED)

    @property
    def failed(self) -> list[SourceResult]:
        """Sources that could not be ingested, each with its one-line error."""
        return self._with(FAILED)

    @property
    def not_followed(self) -> list[SourceResult]:
        """Symbolic links out of a named folder, left alone (`follow_links` follows them)."""
        return self._with(NOT_FOLLOWED)

    @property
    def ok(self) -> bool:
        """True when no source failed."""
        return not self.failed


@dataclass
class _Options:
    profile: RobotProfile | None
    mapping: ParquetMapping
    rows_per_piece: int
    com: bool
    device: str | None
    hook: CommitHook
    labels: dict[str, str] = field(default_factory=dict)
    topics: BagTopics = field(default_factory=BagTopics)
    recover: bool = True
    residuals: bool = False


def ingest_paths(
    paths: Iterable[str | Path],
    lake: Lake | str | Path,
    *,
    strict: bool = False,
    progress: Progress | None = None,
    robot: str | None = None,
    mapping: ParquetMapping | None = None,
    com: bool = True,
    device: str | None = None,
    rows_per_piece: int = 16384,
    commit_hook: CommitHook = no_hook,
    follow_links: bool = False,
    labels: Mapping[str, str] | None = None,
    topics: BagTopics | None = None,
    urdf: str | Path | None = None,
    recover: bool = True,
    residuals: bool = False,
) -> IngestReport:
    """Ingest bags and Parquet files (files, folders searched recursively, globs) into `lake`.

    strict: raise the first source's error instead of going on with the others.
    robot: a profile name (built in or saved in the lake) or a profile file (.toml, .urdf);
        None detects a built-in one from the joint names. urdf: the robot's URDF (`robot`
        then names the profile). A profile from a file is saved in the lake (LAKE/robots/).
    mapping: Parquet column names; com: compute derived CoM channels where the robot is known.
    rows_per_piece: samples decoded before they are written; bounds memory.
    commit_hook: called with a stage name at each commit step (tests kill an ingest there).
    follow_links: follow symbolic links that lead out of a named folder; without it they are
        reported as `not_followed`. Every real folder is walked once either way.
    labels: key -> value put on every run added (see `trajcheck.ingest.labels`).
    topics: the bag topics to read (default: detected, see `BagTopics`).
    recover: read the complete messages of a ROS1 bag or MCAP file that rosbags cannot open
        (cut off: no index, no footer) by a sequential scan, noting it (`ingest.recover`);
        False refuses such files.
    residuals: also compute the torque residual channels `<joint>.residual` where the CoM is
        computed for the shipped robot, the source carries the base pose and pinocchio is
        installed (the `physics` extra; docs/method.md §7.1). Off by default: with 6 training
        runs their normal band is too narrow (a trip walk alarms 2.3 s before its fall).

    A lake that cannot be written (read-only, full) fails each source that needs writing
    with a `LakeWriteError` line; sources already in it are still skipped.
    """
    lake = lake if isinstance(lake, Lake) else Lake(lake)
    try:
        lake.path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise LakeError(f"{lake.path}: cannot create the lake folder: {_why(err)}") from err
    sweep(lake.path)
    opts = _Options(
        profile=ingest_profile(lake.path, robot, urdf),
        mapping=mapping or ParquetMapping(),
        rows_per_piece=rows_per_piece,
        com=com,
        device=device,
        hook=commit_hook,
        labels=check_labels(labels),
        topics=topics or BagTopics(),
        recover=recover,
        residuals=residuals,
    )
    found = discover(paths, follow_links=follow_links)
    report = IngestReport()
    for path, problem in found.problems:
        if strict:
            raise problem
        report.results.append(SourceResult(path, FAILED, error=str(problem)))
    for link in found.not_followed:
        report.results.append(SourceResult(link, NOT_FOLLOWED, error=_link_note(link)))
    total = len(found.sources)
    for i, source in enumerate(found.sources):
        try:
            result = _ingest_source(source, lake, opts)
        except (SourceError, LakeWriteError) as err:
            if strict:
                raise
            result = SourceResult(source.path, FAILED, error=str(err))
        report.results.append(result)
        if progress is not None:
            progress(i + 1, total, source.path)
    return report


def _why(err: OSError) -> str:
    return err.strerror or str(err)


def _link_note(link: Path) -> str:
    try:
        target = str(link.resolve())
    except (OSError, RuntimeError):
        target = "?"
    return f"{link}: a symbolic link out of the named folder (to {target}); not followed"


def _ingest_source(source: Source, lake: Lake, opts: _Options) -> SourceResult:
    try:
        sha = source.sha256()
    except OSError as err:
        raise SourceError(f"{source.path}: cannot read: {err.strerror or err}") from err
    if source.format not in (PARQUET, CSV):
        return _ingest_bag(source, sha, lake, opts)
    return _ingest_parquet(source, sha, lake, opts)


def _ingest_bag(source: Source, sha: str, lake: Lake, opts: _Options) -> SourceResult:
    run_id = make_run_id(sha)
    if runs_file(lake.path, run_id).exists():
        return SourceResult(source.path, SKIPPED, [run_id])
    bag = BagRun(
        source,
        profile=opts.profile,
        rows_per_piece=opts.rows_per_piece,
        topics=opts.topics,
        recover=opts.recover,
    )
    run = RunInput(
        run_id=run_id,
        key=None,
        source=source,
        sha=sha,
        fmt=source.format,
        pieces=bag.pieces(),
        profile_of=lambda: bag.profile,
        stamps=bag.stamps,
        dropped=bag.dropped,
        notes=bag.notes,
        truth=lambda: _sidecar_truth(source, bag.truth, bag.truth_origin),
        sensors_of=lambda: bag.sensor_channels,
    )
    added, n = _write_run(lake, run, opts)
    return SourceResult(source.path, ADDED if added else SKIPPED, [run_id], n)


def _ingest_parquet(source: Source, sha: str, lake: Lake, opts: _Options) -> SourceResult:
    kind = CsvSource if source.format == CSV else ParquetSource
    pqs = kind(
        source, mapping=opts.mapping, profile=opts.profile, rows_per_piece=opts.rows_per_piece
    )
    ids, total, any_added = [], 0, False
    for prun in pqs.runs():
        run_id = make_run_id(sha, prun.key)
        ids.append(run_id)
        if runs_file(lake.path, run_id).exists():
            continue
        run = RunInput(
            run_id=run_id,
            key=prun.key,
            source=source,
            sha=sha,
            fmt=prun.format,
            pieces=prun.pieces,
            profile_of=lambda r=prun: r.profile,
            stamps=Counter({prun.timestamp_source: 1}),
            dropped=prun.dropped,
            notes=prun.notes,
            truth=lambda: _sidecar_truth(source, pqs.truth, pqs.truth and "Parquet metadata"),
            sensors_of=lambda r=prun: r.sensor_channels,
        )
        added, n = _write_run(lake, run, opts)
        any_added |= added
        total += n
    return SourceResult(source.path, ADDED if any_added else SKIPPED, ids, total)


def _sidecar_truth(
    source: Source, truth: str | None, origin: str | None
) -> tuple[str | None, str | None, list[str]]:
    side = source.sidecar()
    if side is None:
        return truth, origin, []
    try:
        text = side.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        return truth, origin, [f"sidecar {side.name} unreadable: {err}"]
    if truth is None:
        return text, f"sidecar {side.name}", []
    try:
        same = json.loads(text) == json.loads(truth)
    except ValueError:
        same = text.strip() == truth.strip()
    return (
        truth,
        origin,
        [] if same else [f"sidecar {side.name} differs from {origin}; {origin} kept"],
    )


def _merge(
    t_ns: np.ndarray, values: np.ndarray, counts: Counter[str]
) -> tuple[np.ndarray, np.ndarray]:
    merged = sort_dedupe(Piece(t_ns, values[:, :, None]), counts)
    return merged.t_ns, merged.joints[:, :, 0]


#: () -> (ground-truth JSON text or None, where it came from or None, notes on it).
TruthOf = Callable[[], tuple[str | None, str | None, list[str]]]


@dataclass
class RunInput:
    """One run as its reader describes it: identity, provenance and the pieces to write.

    pieces: the reader's raw pieces (not yet cleaned or sorted).
    profile_of: the reader's robot profile; it must be known once the first piece is out.
    stamps, dropped, notes: the reader's timestamp-source counts, dropped-message counts and
        remarks; complete once `pieces` is exhausted.
    truth: reads the ground truth (called once, after the samples are staged).
    sensors_of: the run's sensor channels (`trajcheck.ingest.sensors`), known once the first
        piece is out; each piece's `sensors` holds them in this order.
    """

    run_id: str
    key: str | None
    source: Source
    sha: str
    fmt: str
    pieces: Iterator[Piece]
    profile_of: Callable[[], RobotProfile | None]
    stamps: Counter[str]
    dropped: Counter[str]
    notes: list[str]
    truth: TruthOf
    sensors_of: Callable[[], list[str]] = list


def _profile(run: RunInput) -> RobotProfile:
    profile = run.profile_of()
    if profile is None:
        raise NoProfileError(
            f"{run.source.path}: the reader gave samples before it knew the robot profile"
        )
    return profile


@dataclass
class _Staging:
    """One run being written: the writer is made at the first piece, when the profile is known."""

    lake: Lake
    run: RunInput
    opts: _Options
    counts: Counter[str] = field(default_factory=Counter)
    writer: RunWriter | None = None
    profile: RobotProfile | None = None
    with_com: bool = False
    with_residuals: bool = False
    frame: str | None = None
    n_sensors: int = 0
    reported: np.ndarray | None = None  # (J,) joints with a position so far (CoM runs)
    sensor_names: tuple[str, ...] = ()

    def stage(self) -> tuple[RunWriter, RobotProfile]:
        """Clean and stage every piece; the run's writer and profile. SourceError when empty."""
        for raw in self.run.pieces:
            writer, profile = self.writer, self.profile
            if writer is None or profile is None:
                writer, profile = self._open(raw.base is not None)
            piece = sort_dedupe(null_invalid(raw, self.counts), self.counts)
            if len(piece) == 0:
                continue
            values = piece.flat()
            if self.with_com:
                self.frame = com_mod.com_frame(piece, profile)
                com = com_mod.com_values(piece, profile, device=self.opts.device)
                values = np.concatenate([values, com], axis=1)
                self.reported = com_mod.reported(piece, self.reported)
            if self.n_sensors:
                sensors = piece.sensors
                if sensors is None:
                    sensors = np.full((len(piece), self.n_sensors), np.nan)
                values = np.concatenate([values, sensors], axis=1)
            if self.with_residuals:  # docs/method.md §7.1
                res = dynamics.piece_residuals(piece, profile.joint_names, self.sensor_names)
                values = np.concatenate([values, res], axis=1)
            writer.write_piece(piece.t_ns, values)
        if self.writer is None or self.profile is None or self.writer.n_rows == 0:
            dropped = self.run.dropped + self.counts
            raise SourceError(
                f"{self.run.source.path}: no valid sample to ingest"
                + (f" (dropped: {dict(dropped)})" if dropped else "")
            )
        note = com_mod.unreported_note(self.profile, self.reported)
        if note:
            self.run.notes.append(note)
        return self.writer, self.profile

    def _open(self, has_base: bool) -> tuple[RunWriter, RobotProfile]:
        profile = _profile(self.run)
        if not profile.joint_names:
            raise SourceError(
                f"{self.run.source.path}: no joint names in the samples: no channel to ingest"
            )
        self.with_com = self.opts.com and profile.has_com
        sensors = self.run.sensors_of()
        self.n_sensors = len(sensors)
        self.sensor_names = tuple(sensors)
        channels = lake_channels(profile.joint_names, com=self.with_com, sensors=sensors)
        # Torque residuals need the robot's dynamics (the known robot, as for the CoM), the
        # base pose and pinocchio (the `physics` extra).
        self.with_residuals = (
            self.opts.residuals
            and self.with_com
            and has_base
            and dynamics.describes(profile.joint_names)
            and dynamics.available()
        )
        if self.with_residuals:
            channels += dynamics.residual_channels(profile.joint_names)
        self.writer = RunWriter(self.lake.path, self.run.run_id, channels, hook=self.opts.hook)
        self.profile = profile
        return self.writer, profile

    def runs_row(self, writer: RunWriter, profile: RobotProfile) -> dict[str, object]:
        """The runs/ row (see `RUNS_SCHEMA`); resolves overlaps and rebases `t` first."""
        run = self.run
        intervals, t_start, t_end = writer.finish(lambda t, v: _merge(t, v, self.counts))
        truth_text, origin, truth_notes = run.truth()
        labels, label_notes = truth_fields(truth_text, t_start)
        all_counts = run.dropped + self.counts
        n_dropped, reasons, n_nulled = split_counts(all_counts)
        n = writer.n_rows
        src = [k for k, v in run.stamps.items() if v]
        label_notes += self._label(labels)
        return {
            "run_id": run.run_id,
            "run_key": run.key,
            "source_path": str(run.source.path.resolve()),
            "source_sha256": run.sha,
            "format": run.fmt,
            "robot": profile.name,
            "truth": truth_text,
            **labels,
            "n_samples": n,
            "t_start_ns": t_start,
            "t_end_ns": t_end,
            "duration_s": (t_end - t_start) * 1e-9,
            "rate_hz_mean": (n - 1) / ((t_end - t_start) * 1e-9) if t_end > t_start else None,
            **rate_stats(intervals),
            "n_dropped": n_dropped,
            "dropped_reasons": json.dumps(reasons, sort_keys=True),
            "n_nulled": n_nulled,
            "cleaning": json.dumps({k: v for k, v in sorted(all_counts.items()) if v}),
            "timestamp_source": src[0] if len(src) == 1 else "mixed",
            "com_frame": self.frame,
            "channels": json.dumps(writer.channels),
            "notes": "; ".join(
                [*run.notes, *truth_notes, *label_notes]
                + ([f"ground truth from {origin}"] if origin else [])
                + ([f"timestamps: {dict(run.stamps)}"] if len(src) > 1 else [])
            )
            or None,
            "schema_version": schema_version(),
        }

    def _label(self, row: dict[str, object]) -> list[str]:
        """Apply the ingest's labels to the truth's label fields `row` (in place); notes."""
        notes: list[str] = []
        apply_labels(row, self.opts.labels, notes)
        return notes


def _write_run(lake: Lake, run: RunInput, opts: _Options) -> tuple[bool, int]:
    """Stage, describe and commit one run: (added, samples). The staging goes on any error.

    LakeWriteError (naming the source and the refused lake path) when the lake cannot be
    written; the readers turn their own I/O errors into SourceErrors first.
    """
    staging = _Staging(lake, run, opts)
    try:
        writer, profile = staging.stage()
        added = writer.commit(staging.runs_row(writer, profile))
        staging.writer = None  # committed: nothing left to abort
        return added, writer.n_rows
    except IngestError:
        raise
    except OSError as err:
        where = err.filename if err.filename is not None else lake.path
        raise LakeWriteError(
            f"{run.source.path}: cannot write to the lake: {where}: {_why(err)}"
        ) from err
    finally:
        if staging.writer is not None:
            staging.writer.abort()
