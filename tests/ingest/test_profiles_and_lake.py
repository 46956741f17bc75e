"""Robot profiles, the Lake reader API and the raw decoders against rosbags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from ingest_inputs import TS1, TS2, js_raw, make_recording, write_bag

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.ingest import (
    Lake,
    LakeError,
    ProfileError,
    RobotProfile,
    RunNotFoundError,
    get_profile,
    ingest_paths,
)
from trajcheck.ingest.batchdecode import decode_joint_states
from trajcheck.ingest.rawdecode import JointStateDecoder

V1_NAMES = (
    "back_lbz",
    "back_mby",
    "back_ubx",
    "neck_ay",
    "l_leg_uhz",
    "l_leg_mhx",
    "l_leg_lhy",
    "l_leg_kny",
    "l_leg_uay",
    "l_leg_lax",
    "r_leg_uhz",
    "r_leg_mhx",
    "r_leg_lhy",
    "r_leg_kny",
    "r_leg_uay",
    "r_leg_lax",
    "l_arm_usy",
    "l_arm_shx",
    "l_arm_ely",
    "l_arm_elx",
    "l_arm_uwy",
    "l_arm_mwx",
    "r_arm_usy",
    "r_arm_shx",
    "r_arm_ely",
    "r_arm_elx",
    "r_arm_uwy",
    "r_arm_mwx",
)


def test_atlas_profile_is_the_simulators_names_with_v1_aliases() -> None:
    p = get_profile("atlas_like")
    assert p.joint_names == JOINT_NAMES
    assert {p.canonical(n) for n in V1_NAMES} == set(JOINT_NAMES)
    assert p.canonical("l_leg_uay") == "l_leg_aky"
    assert p.canonical("r_arm_mwx") == "r_arm_wrx"
    assert p.canonical("neck_ay") == "neck_ry"
    assert p.canonical("nose") is None


def test_a_log_with_v1_names_ingests_with_canonical_names(tmp_path: Path) -> None:
    rec = make_recording(20, names=V1_NAMES)
    ingest_paths([write_bag(tmp_path / "run", "ros1", rec)], tmp_path / "lake", com=False)
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["robot"] == "atlas_like"
    df = lake.read_run(row["run_id"])
    np.testing.assert_array_equal(df["l_leg_aky.position"].to_numpy(), rec.pos[:, 8])
    np.testing.assert_array_equal(df["back_bkx.effort"].to_numpy(), rec.eff[:, 2])


def test_unknown_robot_ingests_without_com_and_with_a_note(tmp_path: Path) -> None:
    rec = make_recording(10, names=("wheel_l", "wheel_r", "arm"))
    rec.permute = False  # an unknown robot's channels come in its first message's order
    ingest_paths([write_bag(tmp_path / "run", "ros2-mcap", rec)], tmp_path / "lake")
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["robot"] == "unknown"
    assert pd.isna(row["com_frame"])
    assert "unknown robot" in row["notes"]
    assert lake.channels() == [
        f"{j}.{f}"
        for j in ("wheel_l", "wheel_r", "arm")
        for f in ("position", "velocity", "effort")
    ]


def test_bad_profiles_are_rejected() -> None:
    with pytest.raises(ProfileError, match=r"unknown robot profile 'hal'; known profiles"):
        get_profile("hal")
    with pytest.raises(ProfileError, match=r"profile 'x': joint_names has duplicates"):
        RobotProfile("x", ("a", "a"))
    with pytest.raises(ProfileError, match=r"aliases point to names that are not joints: \['c'\]"):
        RobotProfile("x", ("a", "b"), {"z": "c"})


def test_lake_api(tmp_path: Path) -> None:
    bags = [
        write_bag(tmp_path / f"run{i}", "ros1", make_recording(10 + i, seed=i)) for i in range(3)
    ]
    ingest_paths(bags, tmp_path / "lake", com=False)
    lake = Lake(tmp_path / "lake")
    assert len(lake.runs()) == 3
    one = lake.runs(where={"n_samples": "11"})
    assert len(one) == 1
    run_id = one.iloc[0]["run_id"]
    df = lake.read_run(run_id, columns=["l_leg_kny.position"])
    assert list(df.columns) == ["run_id", "t_ns", "t", "l_leg_kny.position"]
    assert df["t"].is_monotonic_increasing
    assert df["t"].iloc[0] == 0.0
    got = {rid: len(d) for rid, d in lake.iter_runs()}
    assert sorted(got.values()) == [10, 11, 12]
    with pytest.raises(RunNotFoundError, match=r"no run 'rnope' in the lake"):
        lake.read_run("rnope")
    with pytest.raises(LakeError, match=r"runs table has no column 'colour'"):
        lake.runs(where={"colour": "red"})
    with pytest.raises(LakeError, match=r"has no column 'no.such'"):
        lake.read_run(run_id, columns=["no.such"])
    (tmp_path / "file").write_text("x")
    with pytest.raises(LakeError, match=r"a lake is a directory, this is a file"):
        Lake(tmp_path / "file")
    assert Lake(tmp_path / "new").runs().empty


@pytest.mark.parametrize("fmt", ["ros1", "ros2-mcap"])
def test_batch_decoder_matches_rosbags_deserialize(fmt: str, rng: np.random.Generator) -> None:
    ts = TS1 if fmt == "ros1" else TS2
    raws = []
    for i in range(40):
        names = [JOINT_NAMES[k] for k in rng.permutation(len(JOINT_NAMES))]
        vel = rng.normal(size=28) if i % 3 else np.array([])
        raws.append(
            js_raw(fmt, 10**18 + i * 999_999, names, rng.normal(size=28), vel, rng.normal(size=28))
        )
    raws.append(js_raw(fmt, 7, ["a_much_longer_joint_name_than_usual", "b"], [1.0, 2.0], [], []))
    scalar = JointStateDecoder(
        cdr=fmt != "ros1", typestore=ts, msgtype="sensor_msgs/msg/JointState"
    )
    batch = decode_joint_states(raws, scalar)
    assert batch.ok.all()
    seen = 0
    for g in batch.groups:
        for k, r in enumerate(g.rows):
            msg = (ts.deserialize_ros1 if fmt == "ros1" else ts.deserialize_cdr)(
                raws[r], "sensor_msgs/msg/JointState"
            )
            assert [g.vocab[x] for x in g.name_idx[k]] == list(msg.name)
            np.testing.assert_array_equal(g.values[k, :, 0], msg.position)
            if len(msg.velocity):
                np.testing.assert_array_equal(g.values[k, :, 1], msg.velocity)
            else:
                assert np.isnan(g.values[k, :, 1]).all()
            assert batch.stamps[r] == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            seen += 1
    assert seen == 41


def test_big_endian_cdr_falls_back_to_rosbags(rng: np.random.Generator) -> None:
    msg = TS2.deserialize_cdr(
        js_raw("ros2-mcap", 5, ["a"], [1.5], [], []), "sensor_msgs/msg/JointState"
    )
    raw = bytes(TS2.serialize_cdr(msg, "sensor_msgs/msg/JointState", little_endian=False))
    scalar = JointStateDecoder(cdr=True, typestore=TS2, msgtype="sensor_msgs/msg/JointState")
    sample = scalar.decode(raw)
    assert scalar.fallbacks == 1
    assert scalar.names[sample.names_id] == ("a",)
    assert np.frombuffer(sample.position, "<f8").tolist() == [1.5]
