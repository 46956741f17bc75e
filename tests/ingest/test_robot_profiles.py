"""Robot profiles from any URDF: robots no one in the project made (the Franka Panda and the
Unitree A1 that ship in pybullet_data, read from the installed package) ingested with `--urdf`,
their CoM against PyBullet's, then fitted and scored through the CLI; the saved profiles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
import pytest
from ingest_inputs import Recording, write_bag
from typer.testing import CliRunner

from trajcheck.core.urdf import parse_urdf
from trajcheck.eval.cli import app
from trajcheck.ingest import Lake
from trajcheck.ingest.layout import ROBOTS
from trajcheck.ingest.profiles import read_profile

runner = CliRunner()
DATA = Path(pybullet_data.getDataPath())
PANDA = DATA / "franka_panda" / "panda.urdf"
A1 = DATA / "a1" / "a1.urdf"
A1_FEET = ("FR_toe", "FL_toe", "RR_toe", "RL_toe")
COM = ["com.x", "com.y", "com.z"]


def joint_motion(urdf: Path, n: int, rate: float, seed: int) -> Recording:
    """A smooth motion of every movable joint inside its URDF limits (n samples at `rate` Hz),
    with the URDF's joint names; positions and velocities consistent (analytic derivative)."""
    model = parse_urdf(urdf.read_text(), str(urdf))
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    pos, vel = [], []
    for j in model.movable:
        lo = -1.0 if j.limits.lower is None else j.limits.lower
        hi = 1.0 if j.limits.upper is None else j.limits.upper
        mid, amp = (lo + hi) / 2, 0.4 * (hi - lo)
        f, ph = rng.uniform(0.3, 1.2), rng.uniform(0, 2 * np.pi)
        pos.append(mid + amp * np.sin(2 * np.pi * f * t + ph))
        vel.append(amp * 2 * np.pi * f * np.cos(2 * np.pi * f * t + ph))
    J = len(model.movable)
    t_ns = 1_700_000_000_000_000_000 + np.round(t * 1e9).astype(np.int64)
    return Recording(
        t_ns, np.array(pos).T, np.array(vel).T, rng.normal(0, 1, (n, J)),
        tuple(j.name for j in model.movable), None, None, seed=seed,
    )  # fmt: skip


def trunk_motion(t_ns: np.ndarray) -> np.ndarray:
    """(N, 13) odometry of a trunk that walks forward, bobs and yaws (twist in the trunk frame)."""
    t = (t_ns - t_ns[0]) * 1e-9
    yaw = 0.3 * np.sin(1.1 * t)
    base = np.zeros((len(t), 13))
    base[:, 0], base[:, 1], base[:, 2] = 0.4 * t, 0.05 * np.sin(t), 0.3 + 0.02 * np.sin(4 * t)
    base[:, 5], base[:, 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    vx, vy, vz = 0.4, 0.05 * np.cos(t), 0.08 * np.cos(4 * t)  # d/dt of the position
    c, s = np.cos(yaw), np.sin(yaw)  # the twist in the trunk frame: R(yaw)^T v
    base[:, 7], base[:, 8], base[:, 9] = c * vx + s * vy, -s * vx + c * vy, vz
    base[:, 12] = 0.33 * np.cos(1.1 * t)  # yaw rate, about the trunk's (and the world's) z
    return base


def pybullet_com(
    urdf: Path, names, q: np.ndarray, base: np.ndarray | None, without: tuple[str, ...] = ()
) -> np.ndarray:
    """(N, 3) CoM from PyBullet's link states (the inertial frames' world positions) and the
    URDF's masses, with the root link's frame placed at the base pose (or at the origin);
    the links `without` left out."""
    model = parse_urdf(urdf.read_text(), str(urdf))
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(urdf), useFixedBase=base is None, physicsClientId=cid)
        joints = [pybullet.getJointInfo(body, i, physicsClientId=cid)
                  for i in range(pybullet.getNumJoints(body, physicsClientId=cid))]  # fmt: skip
        col = {info[1].decode(): i for i, info in enumerate(joints)}
        link_mass = [0.0 if info[12].decode() in without else model.link(info[12].decode()).mass
                     for info in joints]  # fmt: skip
        root = model.link(model.root)
        out = []
        for k in range(len(q)):
            for j, name in enumerate(names):
                pybullet.resetJointState(body, col[name], q[k, j], physicsClientId=cid)
            if base is not None:  # PyBullet places the root's inertial frame: link pose * CoM
                pos, quat = base[k, :3], base[k, 3:7]
                R = np.array(pybullet.getMatrixFromQuaternion(quat)).reshape(3, 3)
                pybullet.resetBasePositionAndOrientation(
                    body, pos + R @ np.array(root.com), quat, physicsClientId=cid
                )
            total = root.mass * np.array(
                pybullet.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
            )
            for i, m in enumerate(link_mass):
                state = pybullet.getLinkState(body, i, computeForwardKinematics=True,
                                              physicsClientId=cid)  # fmt: skip
                total = total + m * np.array(state[0])
            out.append(total / (root.mass + sum(link_mass)))
        return np.array(out)
    finally:
        pybullet.disconnect(cid)


def ingest(args: list[str]) -> None:
    result = runner.invoke(app, ["ingest", *args])
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def robot_lakes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, list]]:
    """Per robot: a lake of 6 runs (2 s at 100 Hz) ingested with --urdf, and the recordings."""
    out = {}
    for name, urdf, odom in (("panda", PANDA, False), ("a1", A1, True)):
        src = tmp_path_factory.mktemp(f"{name}_bags")
        lake = tmp_path_factory.mktemp(name) / "lake"
        recs = []
        for i in range(6):
            rec = joint_motion(urdf, 200, 100.0, seed=i)
            rec.base = trunk_motion(rec.t_ns) if odom else None
            write_bag(src / f"run{i}", ("ros1", "ros2-mcap")[i % 2], rec)
            recs.append(rec)
        profile = src / f"{name}.toml"
        if name == "a1":  # a profile file: the URDF from the installed package, feet, aliases
            feet = ", ".join(f'"{f}"' for f in A1_FEET)
            profile.write_text(f'name = "a1"\nurdf = "{A1}"\nfeet = [{feet}]\n'
                               '[aliases]\nFR_knee = "FR_lower_joint"\n')  # fmt: skip
        ingest([str(src), "--lake", str(lake), "--urdf", str(profile if name == "a1" else urdf)])
        out[name] = (lake, recs)
    return out


@pytest.mark.parametrize("name", ["panda", "a1"])
def test_com_of_a_foreign_urdf_equals_pybullets(robot_lakes, name: str) -> None:
    lake_path, recs = robot_lakes[name]
    lake = Lake(lake_path)
    runs = lake.runs().sort_values("t_start_ns")
    assert set(runs["robot"]) == {name}
    assert set(runs["com_frame"]) == {"root_link" if name == "panda" else "world"}
    urdf = PANDA if name == "panda" else A1
    worst = 0.0
    for i, rec in enumerate(recs[:2]):
        rid = runs.loc[runs["source_path"].str.contains(f"run{i}"), "run_id"].iloc[0]
        df = lake.read_run(rid)
        np.testing.assert_array_equal(df[f"{rec.names[0]}.position"].to_numpy(), rec.pos[:, 0])
        rows = np.arange(0, len(rec.t_ns), 9)
        want = pybullet_com(urdf, rec.names, rec.pos[rows], None if rec.base is None
                            else rec.base[rows])  # fmt: skip
        worst = max(worst, float(np.abs(df[COM].to_numpy()[rows] - want).max()))
    assert worst < 1e-6


def test_com_velocity_is_the_time_derivative_of_the_com(robot_lakes) -> None:
    lake = Lake(robot_lakes["a1"][0])
    rid = lake.runs().sort_values("t_start_ns")["run_id"].iloc[0]
    df = lake.read_run(rid)
    t = df["t"].to_numpy()
    fd = np.gradient(df[COM].to_numpy(), t, axis=0, edge_order=2)[5:-5]
    v = df[["com.vx", "com.vy", "com.vz"]].to_numpy()[5:-5]
    assert np.abs(fd - v).max() < 2e-3 * np.abs(v).max()  # O(dt^2) of a 100 Hz difference


def test_fit_and_score_run_on_foreign_robots(robot_lakes, tmp_path: Path) -> None:
    for name, (lake, recs) in robot_lakes.items():
        model = tmp_path / f"{name}.safetensors"
        fit = runner.invoke(app, ["fit", "--lake", str(lake), "--out", str(model),
                                  "--device", "cpu"])  # fmt: skip
        assert fit.exit_code == 0, fit.output
        channels = 3 * len(recs[0].names) + 6
        assert f"fitted on 6 runs, {channels} channels" in fit.output
        out = tmp_path / f"{name}_scores"
        score = runner.invoke(app, ["score", "--model", str(model), "--lake", str(lake),
                                    "--out", str(out), "--device", "cpu"])  # fmt: skip
        assert score.exit_code in (0, 3), score.output  # 3: some run flagged
        assert "scored 6 runs" in score.output


def test_a_saved_profile_is_found_by_name_and_listed(robot_lakes, tmp_path: Path) -> None:
    lake, recs = robot_lakes["a1"]
    saved = read_profile(lake / ROBOTS / "a1.toml")
    assert saved.feet == A1_FEET
    assert saved.canonical("FR_knee") == "FR_lower_joint"
    assert saved.joint_names == recs[0].names
    rec = joint_motion(A1, 50, 100.0, seed=9)
    rec.names = tuple("FR_knee" if n == "FR_lower_joint" else n for n in rec.names)  # an alias
    bag = write_bag(tmp_path / "later", "ros1", rec)
    ingest([str(bag), "--lake", str(lake), "--robot", "a1"])
    runs = Lake(lake).runs()
    later = runs[runs["source_path"].str.endswith("later.bag")].iloc[0]
    assert later["robot"] == "a1"
    assert later["com_frame"] == "stance_foot"  # no odometry: the lowest toe's frame
    listing = runner.invoke(app, ["robots", "--lake", str(lake)])
    assert listing.exit_code == 0, listing.output
    assert "atlas_like" in listing.output
    assert "a1" in listing.output
    shown = runner.invoke(app, ["robots", "a1", "--lake", str(lake)])
    assert "FR_knee -> FR_lower_joint" in shown.output
    assert "FR_lower_joint" in shown.output


def test_a_different_urdf_under_a_taken_name_is_refused(robot_lakes, tmp_path: Path) -> None:
    lake, _ = robot_lakes["panda"]
    other = tmp_path / "panda.urdf"
    other.write_text(PANDA.read_text().replace('<mass value="2.9"/>', '<mass value="3.9"/>'))
    args = ["ingest", str(tmp_path), "--lake", str(lake), "--urdf", str(other)]
    result = runner.invoke(app, args)
    assert result.exit_code == 1
    assert "a different robot profile 'panda' is already in" in result.output
    assert "Traceback" not in result.output
    (lake / ROBOTS / "panda.urdf").write_text(other.read_text())  # damaged after it was saved
    result = runner.invoke(app, ["robots", "panda", "--lake", str(lake)])
    assert result.exit_code == 1
    assert "does not match the SHA-256" in result.output
    (lake / ROBOTS / "panda.urdf").write_text(PANDA.read_text())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("<robot", "not valid XML"),
        ('<robot name="r"><link name="a"/><link name="b"/></robot>', "expected one root link"),
        ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="floating">'
         '<parent link="a"/><child link="b"/></joint></robot>', "joint type 'floating'"),
        ('<robot name="r"><link name="a"/><joint name="j" type="revolute"><parent link="a"/>'
         '<child link="c"/></joint></robot>', "names no link 'c'"),
    ],
)  # fmt: skip
def test_bad_urdfs_are_one_line_errors(tmp_path: Path, text: str, message: str) -> None:
    urdf = tmp_path / "bad.urdf"
    urdf.write_text(text)
    result = runner.invoke(app, ["ingest", str(tmp_path), "--lake", str(tmp_path / "lake"),
                                 "--urdf", str(urdf)])  # fmt: skip
    assert result.exit_code == 1
    assert message in result.output
    assert str(urdf) in result.output
    assert "Traceback" not in result.output


def test_a_log_without_the_gripper_gets_a_com_from_a_profile_that_leaves_it_out(
    tmp_path: Path,
) -> None:
    rec = joint_motion(PANDA, 40, 100.0, seed=3)
    arm = [i for i, n in enumerate(rec.names) if "finger" not in n]
    rec.names = tuple(rec.names[i] for i in arm)
    rec.pos, rec.vel, rec.eff = rec.pos[:, arm], rec.vel[:, arm], rec.eff[:, arm]
    bag = write_bag(tmp_path / "arm_only", "ros1", rec)
    ingest([str(bag), "--lake", str(tmp_path / "lake"), "--urdf", str(PANDA)])
    row = Lake(tmp_path / "lake").runs().iloc[0]
    assert "no CoM: the log never gives a position of panda_finger_joint1" in row["notes"]
    assert Lake(tmp_path / "lake").read_run(row["run_id"])[COM].isna().all().all()
    fingers = ("panda_leftfinger", "panda_rightfinger")
    links = [lk.name for lk in parse_urdf(PANDA.read_text()).links if lk.name not in fingers]
    profile = tmp_path / "arm.toml"
    quoted = ", ".join(f'"{n}"' for n in links)
    profile.write_text(f'name = "panda_arm"\nurdf = "{PANDA}"\ncom_links = [{quoted}]\n')
    ingest([str(bag), "--lake", str(tmp_path / "lake2"), "--urdf", str(profile)])
    lake = Lake(tmp_path / "lake2")
    row = lake.runs().iloc[0]
    assert not isinstance(row["notes"], str) or "no CoM" not in row["notes"]
    got = lake.read_run(row["run_id"])[COM].to_numpy()
    want = pybullet_com(PANDA, rec.names, rec.pos, None, without=fingers)
    assert np.abs(got - want).max() < 1e-6
