"""Cut-off bags (a recorder killed mid-run), through the command line: every complete message
before the cut is ingested, the run's notes say the bag was recovered and how much was lost,
and `--no-recover` refuses the bag as before."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from ingest_inputs import JS, TS1, js_raw, make_recording, write_bag
from rosbags.rosbag1 import Writer as Writer1
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.ingest import Lake

runner = CliRunner()
NAMES = ("hip", "knee", "ankle")


def _ingest(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, ["ingest", *args])
    return result.exit_code, result.output


def _ros1_bag(path: Path, n: int, *, chunk: int = 16384):  # type: ignore[no-untyped-def]
    """A ROS1 bag of n JointStates in chunks of about `chunk` bytes; the recording and raws."""
    rec = make_recording(n, base=False, names=NAMES)
    raws = [js_raw("ros1", int(t), NAMES, rec.pos[i], rec.vel[i], rec.eff[i])
            for i, t in enumerate(rec.t_ns)]  # fmt: skip
    with Writer1(path) as w:
        w.chunk_threshold = chunk
        c = w.add_connection("/joint_states", JS, typestore=TS1)
        for t, raw in zip(rec.t_ns, raws, strict=True):
            w.write(c, int(t) + 1000, raw)
    return rec, raws


def _complete_before(data: bytes, cut: int, raws: list[bytes]) -> np.ndarray:
    """Indices of the messages whose serialized bytes lie wholly before byte `cut`."""
    ends = []
    for raw in raws:
        at = data.find(raw)
        assert at > 0  # uncompressed: every message's bytes are in the file
        ends.append(at + len(raw))
    return np.flatnonzero(np.asarray(ends) <= cut)


def _check_run(lake: Path, rec, keep: np.ndarray) -> dict:  # type: ignore[no-untyped-def,type-arg]
    runs = Lake(lake).runs()
    assert len(runs) == 1
    row = runs.iloc[0]
    df = Lake(lake).read_run(row["run_id"])
    np.testing.assert_array_equal(df["t_ns"], rec.t_ns[keep])
    np.testing.assert_array_equal(df["knee.position"], rec.pos[keep, 1])
    np.testing.assert_array_equal(df["ankle.effort"], rec.eff[keep, 2])
    return row.to_dict()


@pytest.mark.parametrize("share", [0.10, 0.50, 0.99])
def test_a_cut_ros1_bag_ingests_every_complete_message_before_the_cut(
    tmp_path: Path, share: float
) -> None:
    bag = tmp_path / "run.bag"
    rec, raws = _ros1_bag(bag, 1500)
    data = bag.read_bytes()
    cut = int(len(data) * share)
    bag.write_bytes(data[:cut])
    keep = _complete_before(data, cut, raws)
    assert 0 < keep.size < 1500 or share == 0.99
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "lake"))
    assert code == 0, out
    row = _check_run(tmp_path / "lake", rec, keep)
    assert row["notes"].startswith("recovered by a sequential scan (")
    assert f"{keep.size} complete messages read" in row["notes"]
    lost = cut - (data.find(raws[keep[-1]]) + len(raws[keep[-1]]))
    assert f"{lost} bytes ({100 * lost / cut:.1f} % of the file) after the last" in row["notes"]
    refused = _ingest(str(bag), "--lake", str(tmp_path / "l2"), "--no-recover")
    assert refused[0] == 1
    assert f"Error: {bag}: cannot open the bag: " in refused[1]
    assert not Lake(tmp_path / "l2").run_ids()


def test_an_unindexed_ros1_bag_from_a_killed_writer_is_recovered_whole(tmp_path: Path) -> None:
    bag = tmp_path / "run.bag"
    rec, _ = _ros1_bag(bag, 400)
    data = bytearray(bag.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)  # what the writer leaves until close() patches it
    bag.write_bytes(bytes(data))
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "lake"))
    assert code == 0, out
    row = _check_run(tmp_path / "lake", rec, np.arange(400))
    assert "recovered by a sequential scan (Bag is not indexed" in row["notes"]
    assert "400 complete messages read" in row["notes"]


def _mcap_bag(tmp_path: Path, n: int):  # type: ignore[no-untyped-def]
    rec = make_recording(n, base=False, names=NAMES)
    rec.permute = False
    rec.truth = {"scenario": "trip", "fall_start_ns": int(rec.t_ns[n // 2])}
    bag = write_bag(tmp_path / "run", "ros2-mcap", rec)
    raws = [js_raw("ros2-mcap", int(t), NAMES, rec.pos[i], rec.vel[i], rec.eff[i])
            for i, t in enumerate(rec.t_ns)]  # fmt: skip
    return rec, raws, bag, next(bag.glob("*.mcap"))


@pytest.mark.parametrize("share", [0.10, 0.50, 0.99])
@pytest.mark.parametrize("bare", [False, True])
def test_a_cut_mcap_file_ingests_every_complete_message_before_the_cut(
    tmp_path: Path, share: float, bare: bool
) -> None:
    rec, raws, bag, store = _mcap_bag(tmp_path, 8000)  # chunks of 1 MiB: several of them
    data = store.read_bytes()
    cut = int(len(data) * share)
    store.write_bytes(data[:cut])
    keep = _complete_before(data, cut, raws)
    source = bag
    if bare:  # the storage file on its own, as a crash may leave it
        source = tmp_path / "loose.mcap"
        shutil.move(store, source)
    code, out = _ingest(str(source), "--lake", str(tmp_path / "lake"))
    assert code == 0, out
    row = _check_run(tmp_path / "lake", rec, keep)
    assert row["notes"].count("recovered by a sequential scan (") == 1
    assert f"{keep.size + 1} complete messages read" in row["notes"]  # and the truth's
    assert row["scenario"] == "trip"  # the ground-truth message, logged first, is kept
    if not bare:  # metadata.yaml lists what the bag held: the loss in messages
        listed = yaml.safe_load((bag / "metadata.yaml").read_text())
        total = listed["rosbag2_bagfile_information"]["message_count"]
        assert (
            f"metadata.yaml lists {total} messages, {total - keep.size - 1} of them lost"
            in (row["notes"])
        )
    refused = _ingest(str(source), "--lake", str(tmp_path / "l2"), "--no-recover")
    assert refused[0] == 1
    assert f"Error: {source}: cannot open the bag: " in refused[1]


def test_a_file_with_nothing_to_recover_still_fails_with_its_reason(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\nbroken")
    noise = tmp_path / "noise.bag"
    noise.write_bytes(np.random.default_rng(1).bytes(5000))
    code, out = _ingest(str(bad), str(noise), "--lake", str(tmp_path / "lake"))
    assert code == 1
    errors = [line for line in out.splitlines() if line.startswith("Error:")]
    assert len(errors) == 2
    assert errors[0].startswith(f"Error: {bad}: cannot open the bag: ")
    assert "no complete message to recover" in errors[0]
    assert errors[1].startswith(f"Error: {noise}: cannot open the bag: ")
    assert json.dumps(Lake(tmp_path / "lake").run_ids()) == "[]"
