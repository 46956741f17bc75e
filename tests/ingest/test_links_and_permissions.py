"""Symbolic links (loops, links out of the named folder), special files and permissions.

Issue 11 items 1 and 7: a folder with link loops used to make `trajcheck ingest` run for ever,
and a read-only lake aborted the whole command with a traceback.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from ingest_inputs import lake_digest, make_recording, unprivileged_prefix, write_bag
from typer.testing import CliRunner

from trajcheck.ingest import Lake, ingest_paths
from trajcheck.ingest.sources import discover

PY = sys.executable
CLI = "import sys; from trajcheck.eval.cli import main; sys.argv[0] = 'trajcheck'; main()"


def _loops(root: Path) -> Path:
    """root/d: a/good.bag, a/up -> .. and b/self -> ., b/toa -> ../a (two loops)."""
    d = root / "d"
    (d / "a").mkdir(parents=True)
    (d / "b").mkdir()
    write_bag(d / "a" / "good", "ros1", make_recording(10))
    (d / "a" / "up").symlink_to("..")
    (d / "b" / "self").symlink_to(".")
    (d / "b" / "toa").symlink_to("../a")
    return d


def test_symlink_loops_end_and_the_good_file_lands(tmp_path: Path) -> None:
    d = _loops(tmp_path)
    code = textwrap.dedent(f"""
        from trajcheck.ingest import ingest_paths
        for i, paths in enumerate([[{str(d)!r}], [{str(d / "**" / "*.bag")!r}]]):
            r = ingest_paths(paths, {str(tmp_path)!r} + f"/lake{{i}}", com=False)
            print([x.status for x in r.results], [x.n_samples for x in r.results])
    """)
    # Before the fix the walk grew exponentially and this never returned.
    out = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["['added'] [10]", "['skipped'] [10]"] or (
        out.stdout.splitlines() == ["['added'] [10]", "['added'] [10]"]
    )
    assert len(Lake(tmp_path / "lake0").runs()) == 1
    assert len(Lake(tmp_path / "lake1").runs()) == 1


def test_each_real_folder_is_walked_once(tmp_path: Path) -> None:
    d = _loops(tmp_path)
    (d / "c").symlink_to("a")  # a second way into a/, inside the tree
    found = discover([d, str(d / "**")])
    assert [s.path.name for s in found.sources] == ["good.bag"]
    assert found.problems == []
    assert found.not_followed == []  # every link stays inside d
    named = discover([d / "c"])  # the tree named is a/ now: up/ leads out of it
    assert [s.path.name for s in named.sources] == ["good.bag"]
    assert named.not_followed == [d / "c" / "up"]


def test_links_out_of_the_named_folder_are_listed_not_followed(tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    write_bag(outside / "far", "ros1", make_recording(8, seed=2))
    write_bag(outside / "file", "ros1", make_recording(6, seed=3))
    d = tmp_path / "d"
    d.mkdir()
    write_bag(d / "own", "ros1", make_recording(5, seed=4))
    (d / "ext").symlink_to(outside)
    (d / "linked.bag").symlink_to(outside / "file.bag")
    report = ingest_paths([d], tmp_path / "lake", com=False)
    assert report.ok
    assert [r.n_samples for r in report.added] == [5]
    assert [r.path for r in report.not_followed] == [d / "ext", d / "linked.bag"]
    assert report.not_followed[0].error == (
        f"{d / 'ext'}: a symbolic link out of the named folder (to {outside}); not followed"
    )
    again = ingest_paths([d], tmp_path / "lake", com=False, follow_links=True)
    assert [(r.path.name, r.status, r.n_samples) for r in again.results] == [
        ("far.bag", "added", 8),
        ("file.bag", "added", 6),  # linked.bag is the same file: once
        ("own.bag", "skipped", 0),
    ]
    assert again.not_followed == []
    assert len(Lake(tmp_path / "lake").runs()) == 3


def test_cli_follow_links(tmp_path: Path) -> None:
    from trajcheck.eval.cli import app

    outside = tmp_path / "outside"
    outside.mkdir()
    write_bag(outside / "far", "ros1", make_recording(8, seed=2))
    d = tmp_path / "d"
    d.mkdir()
    (d / "ext").symlink_to(outside)
    lake = str(tmp_path / "lake")
    runner = CliRunner()
    plain = runner.invoke(app, ["ingest", str(d), "--lake", lake, "--no-com"])
    assert plain.exit_code == 0, plain.output
    assert (
        "0 added, 0 skipped (already in the lake), 0 failed, "
        "1 links out of the named folders not followed (--follow-links)"
    ) in plain.output
    follow = runner.invoke(app, ["ingest", str(d), "--lake", lake, "--no-com", "--follow-links"])
    assert follow.exit_code == 0, follow.output
    assert "1 added, 0 skipped (already in the lake), 0 failed\n" in follow.output


def test_a_fifo_named_like_a_bag_fails_at_once(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.bag"
    os.mkfifo(fifo)
    code = (
        "import sys; from trajcheck.ingest import ingest_paths; "
        "r = ingest_paths(sys.argv[1:2], sys.argv[2]); print(r.failed[0].error)"
    )
    # Reading the FIFO to hash it would block for ever.
    out = subprocess.run(
        [PY, "-c", code, str(fifo), str(tmp_path / "lake")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.stdout.strip() == f"{fifo}: not a regular file (a pipe, socket or device)"


def test_a_broken_link_is_named(tmp_path: Path) -> None:
    d = tmp_path / "d"
    d.mkdir()
    (d / "gone.bag").symlink_to(tmp_path / "nowhere.bag")
    report = ingest_paths([d], tmp_path / "lake")
    assert [r.error for r in report.failed] == [f"{d / 'gone.bag'}: a symbolic link to nothing"]
    report = ingest_paths([d / "gone.bag"], tmp_path / "lake")
    assert [r.error for r in report.failed] == [f"{d / 'gone.bag'}: a symbolic link to nothing"]


# -- permissions ---------------------------------------------------------------------------------


def _cli_unprivileged(args: list[str]) -> subprocess.CompletedProcess[str]:
    prefix = unprivileged_prefix()
    if prefix is None:
        pytest.skip("running as root without setpriv: file modes cannot be tested")
    return subprocess.run(
        [*prefix, PY, "-c", CLI, *args], capture_output=True, text=True, timeout=300, check=False
    )


def _read_only(root: Path) -> None:
    for p in [root, *root.rglob("*")]:
        if not p.is_symlink():
            p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def _writable(root: Path) -> None:
    for p in [root, *root.rglob("*")]:
        if not p.is_symlink():
            p.chmod(p.stat().st_mode | stat.S_IWUSR)


def test_a_read_only_lake_fails_each_new_file_with_one_line(tmp_path: Path) -> None:
    old = write_bag(tmp_path / "old", "ros1", make_recording(10, seed=1))
    new = [write_bag(tmp_path / f"new{i}", "ros1", make_recording(12, seed=5 + i)) for i in (0, 1)]
    lake = tmp_path / "lake"
    ingest_paths([old], lake, com=False)
    before = lake_digest(lake)
    _read_only(lake)
    try:
        out = _cli_unprivileged(["ingest", str(new[0]), str(old), str(new[1]), "--lake", str(lake)])
    finally:
        _writable(lake)
    assert out.returncode == 1, out.stderr
    assert "Traceback" not in out.stderr
    errors = out.stderr.strip().splitlines()
    assert len(errors) == 2
    for bag, line in zip(new, errors, strict=True):
        assert line.startswith(f"Error: {bag}: cannot write to the lake: {lake / '_staging'}")
        assert line.endswith(": Permission denied")
    assert "0 added, 1 skipped (already in the lake), 2 failed" in out.stdout
    assert lake_digest(lake) == before


def test_a_lake_that_cannot_be_created_is_one_line(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(5))
    parent = tmp_path / "ro"
    parent.mkdir()
    _read_only(parent)
    try:
        out = _cli_unprivileged(["ingest", str(bag), "--lake", str(parent / "lake")])
    finally:
        _writable(parent)
    assert out.returncode == 1
    assert out.stderr.strip() == (
        f"Error: {parent / 'lake'}: cannot create the lake folder: Permission denied"
    )


def test_unreadable_sources_fail_one_by_one(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    good = write_bag(tmp_path / "src" / "good", "ros1", make_recording(5))
    secret = write_bag(tmp_path / "src" / "secret", "ros1", make_recording(6, seed=2))
    closed = tmp_path / "src" / "closed"
    closed.mkdir()
    write_bag(closed / "inside", "ros1", make_recording(7, seed=3))
    secret.chmod(0)
    closed.chmod(0)
    try:
        out = _cli_unprivileged(["ingest", str(tmp_path / "src"), "--lake", str(tmp_path / "lake")])
    finally:
        closed.chmod(0o755)
        secret.chmod(0o644)
    assert out.returncode == 1, out.stderr
    assert out.stderr.strip().splitlines() == [
        f"Error: {closed}: cannot list this folder: Permission denied",
        f"Error: {secret}: cannot read: Permission denied",
    ]
    assert "1 added, 0 skipped (already in the lake), 2 failed" in out.stdout
    assert [
        len(Lake(tmp_path / "lake").read_run(i)) for i in Lake(tmp_path / "lake").run_ids()
    ] == [5]
    assert good.exists()
