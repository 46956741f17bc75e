"""Choices at ingest, through the command line: labels (`--set`), topics, pattern renames;
and `Lake.read_run` frames that the detector scores as they are."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from ingest_inputs import JS, TS1, make_recording, write_bag
from rosbags.rosbag1 import Writer as Writer1
from sensor_inputs import make_sensors, write_sensor_bag
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.detect import Detector
from trajcheck.ingest import SENSOR_CHANNELS, Lake
from trajcheck.ingest.channels import joint_channels

runner = CliRunner()
NAMES = ("hip", "knee")


def _ingest(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, ["ingest", *args])
    return result.exit_code, result.output


def _small(n: int = 120, seed: int = 1):  # type: ignore[no-untyped-def]
    return make_recording(n, base=False, names=NAMES, seed=seed)


def test_set_labels_every_run_and_where_selects_them_in_fit(tmp_path: Path) -> None:
    lake = tmp_path / "lake"
    bags = [write_bag(tmp_path / f"b{i}", "ros1", _small(seed=i)) for i in range(7)]
    code, out = _ingest(
        *map(str, bags[:6]),
        "--lake",
        str(lake),
        "--set",
        "scenario=normal",
        "--set",
        "operator=bob",
        "--set",
        "seed=42",
    )
    assert code == 0, out
    code, out = _ingest(str(bags[6]), "--lake", str(lake), "--set", "operator=al")
    assert code == 0, out
    runs = Lake(lake).runs()
    assert (runs["operator"] == "bob").sum() == 6
    assert (runs["operator"] == "al").sum() == 1
    bob = runs[runs["operator"] == "bob"]
    assert set(bob["scenario"]) == {"normal"}
    assert set(bob["seed"]) == {42}
    assert json.loads(bob["labels"].iloc[0]) == {
        "operator": "bob",
        "scenario": "normal",
        "seed": "42",
    }
    assert runs.loc[runs["operator"] == "al", "scenario"].isna().all()
    assert len(Lake(lake).runs({"operator": "bob", "scenario": "normal"})) == 6
    # The --where path of fit reads the labels: six runs labelled bob, not the seventh.
    model = tmp_path / "m.safetensors"
    fit = runner.invoke(
        app,
        [
            "fit",
            "--lake",
            str(lake),
            "--out",
            str(model),
            "--where",
            "operator=bob",
            "--device",
            "cpu",
        ],
    )
    assert fit.exit_code == 0, fit.output
    assert "fitted on 6 runs" in fit.output
    none = runner.invoke(
        app, ["fit", "--lake", str(lake), "--out", str(model), "--where", "operator=carol"]
    )
    assert none.exit_code != 0
    assert "no runs match operator=carol" in none.output


def test_set_overrides_the_ground_truth_with_a_note(tmp_path: Path) -> None:
    rec = _small()
    rec.truth = {"scenario": "knee_damping", "behavior": "walk"}
    bag = write_bag(tmp_path / "b", "ros2-sqlite3", rec)
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "lake"), "--set", "scenario=normal")
    assert code == 0, out
    row = Lake(tmp_path / "lake").runs().iloc[0]
    assert row["scenario"] == "normal"
    assert row["behavior"] == "walk"
    assert "label scenario=normal (--set) replaces the ground truth's knee_damping" in row["notes"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "robot=hal"], "--set robot=hal: 'robot' is a runs column ingest fills itself"),
        (["--set", "seed=abc"], "--set seed=abc: seed must be an integer"),
        (["--set", "novalue"], "--set takes KEY=VALUE, got 'novalue'"),
        (["--set", "a b=1"], "--set a b=1: a label key is a name"),
        (["--set", "k=1", "--set", "k=2"], "--set k given twice: '1' and '2'"),
        (["--wrench-topic", "hand=/x"], "--wrench-topic takes l_foot=TOPIC or r_foot=TOPIC"),
        (["--rename", "J_(.*=x"], "--rename J_(.*=x: bad pattern: missing ), unterminated"),
        (["--rename", r"J_(.*)=\2.position"], "the pattern has 1 group(s), no group 2"),
    ],
)
def test_bad_choices_are_one_line_errors_before_any_file(
    tmp_path: Path, args: list[str], message: str
) -> None:
    bag = write_bag(tmp_path / "b", "ros1", _small(20))
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "lake"), *args)
    assert code == 1
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    assert lines[0].startswith("Error: ")
    assert message in lines[0]
    assert not (tmp_path / "lake" / "runs").exists()


def _two_joint_topics(path: Path) -> Path:
    """A ROS1 bag with JointStates on /robot/js (20 messages) and a decoy /joint_states (30)."""
    from ingest_inputs import js_raw

    a, b = _small(20, seed=1), _small(30, seed=2)
    with Writer1(path) as w:
        ca = w.add_connection("/robot/js", JS, typestore=TS1)
        cb = w.add_connection("/joint_states", JS, typestore=TS1)
        cs = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS1)
        for rec, conn in ((a, ca), (b, cb)):
            for i, t in enumerate(rec.t_ns):
                raw = js_raw("ros1", int(t), NAMES, rec.pos[i], rec.vel[i], rec.eff[i])
                w.write(conn, int(t) + 1000, raw)
        w.write(
            cs,
            int(a.t_ns[0]),
            TS1.serialize_ros1(TS1.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"),
        )
    return path


def test_joint_topic_option_picks_the_topic_and_names_missing_ones(tmp_path: Path) -> None:
    bag = _two_joint_topics(tmp_path / "two.bag")
    lake = tmp_path / "lake"
    code, out = _ingest(str(bag), "--lake", str(lake))
    assert code == 0, out
    assert Lake(lake).runs()["n_samples"].tolist() == [30]  # detected: /joint_states
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "l2"), "--joint-topic", "/robot/js")
    assert code == 0, out
    row = Lake(tmp_path / "l2").runs().iloc[0]
    assert row["n_samples"] == 20
    assert "JointState topic /robot/js used; ignored ['/joint_states']" in row["notes"]
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "l3"), "--joint-topic", "/nope")
    assert code == 1
    assert (
        f"Error: {bag}: no topic /nope (--joint-topic); topics: /chatter (std_msgs/msg/String)"
        in out
    )
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "l3"), "--joint-topic", "/chatter")
    assert code == 1
    assert (
        f"Error: {bag}: topic /chatter (--joint-topic) is std_msgs/msg/String, "
        "not sensor_msgs/msg/JointState"
    ) in out


def test_odom_topic_option(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "b", "ros1", make_recording(30, base=True))
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "l1"), "--odom-topic", "/base/odom")
    assert code == 0, out
    assert Lake(tmp_path / "l1").runs()["com_frame"].tolist() == ["world"]
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "l2"), "--odom-topic", "/odom")
    assert code == 1
    assert f"Error: {bag}: no topic /odom (--odom-topic); topics: " in out


def test_wrench_and_imu_topic_options(tmp_path: Path) -> None:
    rec = _small(60)
    topics = {"l_foot": "/left/ft", "r_foot": "/right/ft", "imu": "/pelvis/imu"}
    bag = write_sensor_bag(tmp_path / "s", "ros2-mcap", rec, make_sensors(rec.t_ns), topics=topics)
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "l1"))
    assert code == 0, out
    assert not set(SENSOR_CHANNELS) & set(Lake(tmp_path / "l1").channels())  # not detected
    code, out = _ingest(
        str(bag),
        "--lake",
        str(tmp_path / "l2"),
        "--wrench-topic",
        "l_foot=/left/ft",
        "--wrench-topic",
        "r_foot=/right/ft",
        "--imu-topic",
        "/pelvis/imu",
    )
    assert code == 0, out
    lake = Lake(tmp_path / "l2")
    assert lake.channels()[-len(SENSOR_CHANNELS) :] == list(SENSOR_CHANNELS)
    df = lake.read_run(lake.run_ids()[0])
    assert df["imu.orientation.w"].notna().all()
    code, out = _ingest(str(bag), "--lake", str(tmp_path / "l3"), "--imu-topic", "/left/ft")
    assert code == 1
    assert (
        "topic /left/ft (--imu-topic) is geometry_msgs/msg/WrenchStamped, not sensor_msgs/msg/Imu"
        in out
    )


def test_pattern_renames_map_columns_and_refuse_collisions(tmp_path: Path) -> None:
    path = tmp_path / "log.parquet"
    t = np.arange(50) * 2_000_000
    pd.DataFrame(
        {
            "t_ns": t,
            "JOINT_hip_pos": np.sin(t * 1e-9),
            "JOINT_knee_pos": np.cos(t * 1e-9),
            "JOINT_knee_vel": -np.sin(t * 1e-9),
            "other": 1.0,
        }
    ).to_parquet(path)
    code, out = _ingest(
        str(path),
        "--lake",
        str(tmp_path / "l1"),
        "--rename",
        r"JOINT_(.*)_pos=\1.position",
        "--rename",
        r"JOINT_(?P<j>.*)_vel=\g<j>.velocity",
    )
    assert code == 0, out
    lake = Lake(tmp_path / "l1")
    assert lake.channels() == joint_channels(("hip", "knee"))
    df = lake.read_run(lake.run_ids()[0])
    np.testing.assert_array_equal(df["knee.velocity"], -np.sin(t * 1e-9))
    np.testing.assert_array_equal(df["hip.position"], np.sin(t * 1e-9))
    assert df["hip.velocity"].isna().all()
    code, out = _ingest(
        str(path), "--lake", str(tmp_path / "l2"), "--rename", r"JOINT_.*_pos=hip.position"
    )
    assert code == 1
    assert (
        f"Error: {path}: --rename gives columns 'JOINT_hip_pos' and 'JOINT_knee_pos' the one "
        "name 'hip.position'"
    ) in out
    # An exact name wins over a pattern; plain SOURCE=CHANNEL pairs work as before.
    code, out = _ingest(
        str(path),
        "--lake",
        str(tmp_path / "l3"),
        "--rename",
        "JOINT_hip_pos=hip.position",
        "--rename",
        r"JOINT_(.*)_pos=\1.position",
    )
    assert code == 0, out


def test_read_run_frames_score_as_they_are(tmp_path: Path) -> None:
    bags = [write_bag(tmp_path / f"b{i}", "ros1", _small(200, seed=i)) for i in range(7)]
    code, out = _ingest(*map(str, bags), "--lake", str(tmp_path / "lake"))
    assert code == 0, out
    lake = Lake(tmp_path / "lake")
    ids = lake.run_ids()
    df = lake.read_run(ids[0], columns=["hip.position"])
    assert list(df.columns) == ["run_id", "t_ns", "t", "hip.position"]
    assert set(df["run_id"]) == {ids[0]}
    det = Detector(device="cpu").fit(
        pd.concat([lake.read_run(i) for i in ids[1:]]), channels=["hip.position", "knee.position"]
    )
    samples, runs = det.score(lake.read_run(ids[0]))
    assert runs["run_id"].tolist() == [ids[0]]
    assert len(samples) == 200
