"""Find ingestible sources among files, folders (recursive) and globs; hash their content.

Folders are walked once per real folder: a symbolic link is followed only while it stays
inside the tree the user named (or anywhere with `follow_links`), and a folder already walked
is never walked again, so link loops cannot make the walk run for ever. Links that lead out
of the tree are reported (`Discovery.not_followed`), never silently dropped.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
import stat
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from trajcheck.ingest.errors import MissingSourceError, SourceError, UnsupportedSourceError

#: Source formats, as recorded in runs.format (Parquet layouts are decided when read).
ROS1 = "ros1"
ROS2_SQLITE = "ros2-sqlite3"
ROS2_MCAP = "ros2-mcap"
PARQUET = "parquet"
CSV = "csv"
_SUFFIXES = {
    ".bag": ROS1, ".db3": ROS2_SQLITE, ".mcap": ROS2_MCAP, ".parquet": PARQUET, ".csv": CSV
}  # fmt: skip
_TRUTH_SUFFIX = ".truth.json"


@dataclass(frozen=True)
class Source:
    """One ingestible input.

    path: the file, or the ROS2 bag folder.
    format: ros1 | ros2-sqlite3 | ros2-mcap | parquet | csv.
    content: the files whose bytes identify the source (hashed in this order).
    note: how the source was found, when that matters (e.g. a folder without metadata.yaml).
    """

    path: Path
    format: str
    content: tuple[Path, ...]
    note: str | None = None

    def sha256(self) -> str:
        """Hex sha256 over the content files' bytes (each prefixed by its name and size)."""
        h = hashlib.sha256()
        for f in self.content:
            h.update(f"{f.name}\0{f.stat().st_size}\0".encode())
            with f.open("rb") as fh:
                while block := fh.read(1 << 20):
                    h.update(block)
        return h.hexdigest()

    def sidecar(self) -> Path | None:
        """`<source>.truth.json` next to the source (or next to its bag folder), if present."""
        candidates = [self.path.with_name(self.path.name + _TRUTH_SUFFIX)]
        if os.path.isfile(self.path) and self.format in (ROS2_SQLITE, ROS2_MCAP):
            parent = self.path.parent
            candidates.append(parent.with_name(parent.name + _TRUTH_SUFFIX))
        return next((c for c in candidates if os.path.isfile(c)), None)


def _ros2_folder(folder: Path) -> Source:
    storage = sorted(p for p in folder.iterdir() if p.suffix in (".db3", ".mcap"))
    fmt = ROS2_MCAP if storage and all(p.suffix == ".mcap" for p in storage) else ROS2_SQLITE
    return Source(folder, fmt, (folder / "metadata.yaml", *storage))


def classify(path: Path) -> Source:
    """The Source at `path` (a file, or a folder holding metadata.yaml)."""
    if os.path.isdir(path):
        if os.path.isfile(path / "metadata.yaml"):
            return _ros2_folder(path)
        raise UnsupportedSourceError(f"{path}: a folder without metadata.yaml is not a ROS2 bag")
    fmt = _SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise UnsupportedSourceError(
            f"{path}: unknown file type {path.suffix!r}; "
            "expected .bag, .db3, .mcap, .parquet or .csv"
        )
    _check_regular(path)
    note = None
    if fmt in (ROS2_SQLITE, ROS2_MCAP) and not os.path.isfile(path.parent / "metadata.yaml"):
        note = "ROS2 storage file read without metadata.yaml"
    return Source(path, fmt, (path,), note)


def _check_regular(path: Path) -> None:
    """UnsupportedSourceError for a FIFO, socket or device: reading one could block for ever."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return  # a missing or unreadable file is reported when it is read
    if not stat.S_ISREG(mode):
        raise UnsupportedSourceError(f"{path}: not a regular file (a pipe, socket or device)")


def _is_lake(folder: Path) -> bool:
    return os.path.isdir(folder / "runs") and os.path.isdir(folder / "samples")


@dataclass
class Discovery:
    """What `discover` found.

    sources: the sources, once each, in the order found.
    problems: (path, error) for names that match nothing, are not ingestible when named
        explicitly, or cannot be listed.
    not_followed: symbolic links left alone because they lead out of the named tree.
    """

    sources: list[Source] = field(default_factory=list)
    problems: list[tuple[Path, SourceError]] = field(default_factory=list)
    not_followed: list[Path] = field(default_factory=list)


class _Walker:
    """Lists a tree once per real folder; follows links only inside `root` unless told.

    root: the folder the user named; follow_links: follow links that lead out of it too.
    """

    def __init__(self, root: Path, follow_links: bool, found: Discovery) -> None:
        self.root = _real(root) or root.absolute()
        self.follow_links = follow_links
        self.found = found
        self.visited: set[Path] = set()

    def enters(self, folder: Path) -> bool:
        """Whether to walk `folder` (a folder or a link to one); marks it walked."""
        real = _real(folder)
        if real is None or real in self.visited:
            return False
        if os.path.islink(folder) and not self.allows(folder, real):
            return False
        self.visited.add(real)
        return True

    def allows(self, link: Path, real: Path) -> bool:
        """Whether the link `link` (resolving to `real`) may be followed; reports it if not."""
        if self.follow_links or real == self.root or self.root in real.parents:
            return True
        if link not in self.found.not_followed:
            self.found.not_followed.append(link)
        return False

    def takes(self, file: Path) -> bool:
        """Whether the file `file` (maybe a link) is in the tree, or may be read anyway."""
        if not os.path.islink(file):
            return True
        real = _real(file)
        if real is None:
            self.found.problems.append(
                (file, MissingSourceError(f"{file}: a symbolic link to nothing"))
            )
            return False
        return self.allows(file, real)

    def children(self, folder: Path, hidden: tuple[str, ...]) -> list[Path]:
        """Sorted entries of `folder` but names starting with `hidden`; a problem if unlisted."""
        try:
            names = sorted(os.listdir(folder))
        except OSError as err:
            self.found.problems.append(
                (folder, SourceError(f"{folder}: cannot list this folder: {_why(err)}"))
            )
            return []
        return [folder / n for n in names if not n.startswith(hidden)]


def _real(path: Path) -> Path | None:
    try:
        real = path.resolve(strict=True)
    except (OSError, RuntimeError):  # broken link, link loop, unreadable
        return None
    return real


def _why(err: OSError) -> str:
    return err.strerror or str(err)


def _walk(folder: Path, walker: _Walker) -> list[Source]:
    """Sources under `folder`, depth first in name order (`.` and `_` names skipped)."""
    found: list[Source] = []
    stack: list[Iterator[Path]] = [iter([folder])]
    while stack:
        child = next(stack[-1], None)
        if child is None:
            stack.pop()
        elif os.path.isdir(child):
            if not walker.enters(child):
                continue
            if os.path.isfile(child / "metadata.yaml"):
                found.append(_ros2_folder(child))
            elif not _is_lake(child):  # a lake's own files are not new sources
                stack.append(iter(walker.children(child, (".", "_"))))
        elif child.suffix.lower() in _SUFFIXES and walker.takes(child):
            try:
                found.append(classify(child))
            except UnsupportedSourceError as err:
                walker.found.problems.append((child, err))
    return found


def _pattern_regex(parts: list[str]) -> re.Pattern[str]:
    """Regex over '/'-joined relative paths for glob segments (`**` = any number of folders)."""
    out = []
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if part == "**":
            out.append(".*" if last else "(?:[^/]+/)*")
            continue
        seg = "".join("[^/]*" if c == "*" else "[^/]" if c == "?" else re.escape(c) for c in part)
        seg = re.sub(r"\\\[(!?)(.*?)\\\]", lambda m: f"[{'^' if m[1] else ''}{m[2]}]", seg)
        out.append(seg + ("" if last else "/"))
    return re.compile("".join(out) + r"\Z")


def _tree(root: Path, walker: _Walker) -> Iterator[tuple[str, Path]]:
    """(relative posix path, path) of everything under `root`, each real folder once."""
    if not walker.enters(root):
        return
    stack: list[tuple[str, Iterator[Path]]] = [("", iter(walker.children(root, (".",))))]
    while stack:
        rel, children = stack[-1]
        child = next(children, None)
        if child is None:
            stack.pop()
            continue
        real = _real(child) if os.path.islink(child) else None
        if real is not None and not walker.allows(child, real):
            continue
        name = f"{rel}{child.name}"
        yield name, child
        if os.path.isdir(child) and walker.enters(child):
            stack.append((f"{name}/", iter(walker.children(child, (".",)))))


def _glob(pattern: str, follow_links: bool, found: Discovery) -> tuple[list[Path], Path | None]:
    """Paths matching `pattern`, and the folder a `**` pattern walks (None without `**`).

    `**` walks the folder before the first wildcard once per real folder, following links
    only inside it (anywhere with `follow_links`); other patterns are expanded by `glob`.
    """
    if "**" not in pattern:
        return [Path(m) for m in sorted(glob.glob(pattern))], None
    parts = list(Path(pattern).parts)
    first = next(i for i, p in enumerate(parts) if glob.has_magic(p))
    base = Path(*parts[:first]) if first else Path()
    regex = _pattern_regex(parts[first:])
    walker = _Walker(base, follow_links, found)
    return sorted(p for rel, p in _tree(base, walker) if regex.match(rel)), base


def discover(paths: Iterable[str | Path], *, follow_links: bool = False) -> Discovery:
    """Sources named by `paths` (files, folders searched recursively, glob patterns).

    follow_links: follow symbolic links that lead out of a named folder (they are listed in
    `not_followed` otherwise). Every real folder is walked once, whatever the links.
    """
    sources: dict[Path, Source] = {}
    found = Discovery()
    for raw in paths:
        text = str(raw)
        magic = glob.has_magic(text)
        matches, base = _glob(text, follow_links, found) if magic else ([Path(text)], None)
        if magic and not matches:
            found.problems.append(
                (Path(text), MissingSourceError(f"{text}: the pattern matches no file"))
            )
        # The folders a `**` pattern matched are one tree (the base's): each walked once.
        shared = None if base is None else _Walker(base, follow_links, found)
        for path in matches:
            walker = shared or _Walker(path, follow_links, found)
            for s in _named(path, magic, walker):
                sources.setdefault(_real(s.path) or s.path.absolute(), s)
    found.sources = list(sources.values())
    return found


def _named(path: Path, magic: bool, walker: _Walker) -> list[Source]:
    """The sources at one named or matched path; problems go to `walker.found`."""
    found = walker.found
    try:
        os.stat(path)
    except FileNotFoundError:
        what = "a symbolic link to nothing" if os.path.islink(path) else "no such file or folder"
        found.problems.append((path, MissingSourceError(f"{path}: {what}")))
        return []
    except (OSError, ValueError) as err:  # ValueError: a NUL in the name
        why = _why(err) if isinstance(err, OSError) else str(err)
        found.problems.append((path, MissingSourceError(f"{path}: cannot read: {why}")))
        return []
    if os.path.isdir(path) and not os.path.isfile(path / "metadata.yaml"):
        before = len(found.problems) + len(found.not_followed)
        sources = _walk(path, walker)
        quiet = len(found.problems) + len(found.not_followed) > before
        if not sources and not magic and not quiet:
            found.problems.append(
                (path, MissingSourceError(f"{path}: no bag, Parquet or CSV file in this folder"))
            )
        return sources
    try:
        return [classify(path)]
    except UnsupportedSourceError as err:
        if not magic:
            found.problems.append((path, err))
        return []
