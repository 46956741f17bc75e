"""`trajcheck ingest`: summary table, exit status, options reach the API.

Through the command line (CliRunner) and as the plain function `trajcheck.eval.cli.ingest.ingest`.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import typer
from ingest_inputs import make_recording, write_bag
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.cli.ingest import ingest, parse_rename
from trajcheck.ingest import Lake, MappingError, ProfileError

runner = CliRunner()


def test_ingest_adds_then_skips_and_summarises(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(20))
    lake = tmp_path / "lake"
    result = runner.invoke(app, ["ingest", str(bag), "--lake", str(lake), "--no-com"])
    assert result.exit_code == 0, result.output
    assert "1 added, 0 skipped (already in the lake), 0 failed" in result.output
    run_id = Lake(lake).run_ids()[0]
    assert run_id in result.output
    again = runner.invoke(app, ["ingest", str(tmp_path / "*.bag"), "--lake", str(lake)])
    assert again.exit_code == 0
    assert "0 added, 1 skipped (already in the lake), 0 failed" in again.output


def test_a_failed_file_gives_exit_1_with_its_reason(tmp_path: Path) -> None:
    good = write_bag(tmp_path / "good", "ros1", make_recording(10))
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\nbroken")
    lake = tmp_path / "lake"
    result = runner.invoke(app, ["ingest", str(good), str(bad), "--lake", str(lake), "--no-com"])
    assert result.exit_code == 1
    assert "1 added, 0 skipped (already in the lake), 1 failed" in result.output
    assert f"Error: {bad}: cannot open the bag" in result.output
    strict = runner.invoke(
        app, ["ingest", str(bad), str(good), "--lake", str(tmp_path / "l2"), "--strict"]
    )
    assert strict.exit_code == 1
    assert strict.output.strip().startswith(f"Error: {bad}: cannot open the bag")
    assert Lake(tmp_path / "l2").runs().empty


def test_unknown_robot_profile_is_a_clean_error(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(5))
    result = runner.invoke(
        app, ["ingest", str(bag), "--lake", str(tmp_path / "l"), "--robot", "hal"]
    )
    assert result.exit_code == 1
    assert (
        result.output.strip()
        == "Error: unknown robot profile 'hal'; known profiles: ['atlas_like']"
    )


def test_parquet_mapping_options(tmp_path: Path) -> None:
    path = tmp_path / "log.parquet"
    pd.DataFrame({"ms": [0, 10, 20], "HIP": [0.1, 0.2, 0.3]}).to_parquet(path)
    args = [
        "ingest",
        str(path),
        "--lake",
        str(tmp_path / "lake"),
        "--time-column",
        "ms",
        "--time-unit",
        "ms",
        "--rename",
        "HIP=hip.position",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    lake = Lake(tmp_path / "lake")
    df = lake.read_run(lake.run_ids()[0])
    assert df["t_ns"].tolist() == [0, 10_000_000, 20_000_000]
    assert df["hip.position"].tolist() == [0.1, 0.2, 0.3]
    bad = runner.invoke(
        app, ["ingest", str(path), "--lake", str(tmp_path / "x"), "--rename", "HIP"]
    )
    assert bad.exit_code == 1
    assert "Error: --rename takes SOURCE=CHANNEL, got 'HIP'" in bad.output
    unit = runner.invoke(
        app, ["ingest", str(path), "--lake", str(tmp_path / "x"), "--time-unit", "h"]
    )
    assert "Error: Parquet time unit must be auto, s, ms, us or ns, not 'h'" in unit.output
    lay = runner.invoke(
        app, ["ingest", str(path), "--lake", str(tmp_path / "x"), "--layout", "tall"]
    )
    assert "Error: Parquet layout must be auto, wide or long, not 'tall'" in lay.output


# -- the plain function, without CliRunner -------------------------------------------------------


def test_parse_rename_splits_at_the_first_equals() -> None:
    assert parse_rename(None) == {}
    assert parse_rename(["HIP=hip.position", "a=b=c", "HIP=hip.velocity"]) == {
        "HIP": "hip.velocity",  # the last pair for a source wins
        "a": "b=c",
    }
    for bad in ("HIP", "=hip.position", "HIP="):
        with pytest.raises(MappingError, match=f"--rename takes SOURCE=CHANNEL, got {bad!r}"):
            parse_rename([bad])


def test_ingest_function_counts_and_raises_exit_1_for_a_failed_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = write_bag(tmp_path / "good", "ros1", make_recording(10))
    lake = tmp_path / "lake"
    assert ingest([str(good)], lake, com=False) is None
    assert "1 added, 0 skipped (already in the lake), 0 failed" in capsys.readouterr().out
    assert len(Lake(lake).read_run(Lake(lake).run_ids()[0])) == 10
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\nbroken")
    with pytest.raises(typer.Exit) as info:
        ingest([str(good), str(bad)], lake, com=False)
    assert info.value.exit_code == 1
    captured = capsys.readouterr()
    assert "0 added, 1 skipped (already in the lake), 1 failed" in captured.out
    assert captured.err.startswith(f"Error: {bad}: cannot open the bag")
    assert captured.err.count("\n") == 1  # one line for the one failed file


def test_ingest_function_raises_the_stages_error_for_bad_options(tmp_path: Path) -> None:
    path = tmp_path / "log.parquet"
    pd.DataFrame({"t": [0.0, 0.01], "HIP": [0.1, 0.2]}).to_parquet(path)
    lake = tmp_path / "lake"
    with pytest.raises(MappingError, match="Parquet layout must be auto, wide or long"):
        ingest([str(path)], lake, layout="tall")
    with pytest.raises(MappingError, match="got 'HIP'"):
        ingest([str(path)], lake, rename=["HIP"], layout="tall")  # --rename is read first
    with pytest.raises(ProfileError, match="unknown robot profile 'hal'"):
        ingest([str(path)], lake, robot="hal", strict=True)


def test_residuals_option_adds_a_torque_residual_channel_per_joint(tmp_path: Path) -> None:
    pytest.importorskip("pinocchio", reason="the physics extra (pin) is not installed")
    from trajcheck.core.robot import JOINT_NAMES

    bag = write_bag(tmp_path / "run", "ros1", make_recording(40))
    plain, with_res = tmp_path / "plain", tmp_path / "res"
    assert runner.invoke(app, ["ingest", str(bag), "--lake", str(plain)]).exit_code == 0
    result = runner.invoke(app, ["ingest", str(bag), "--lake", str(with_res), "--residuals"])
    assert result.exit_code == 0, result.output
    df0 = Lake(plain).read_run(Lake(plain).run_ids()[0])
    df1 = Lake(with_res).read_run(Lake(with_res).run_ids()[0])
    added = sorted(set(df1.columns) - set(df0.columns))
    assert added == sorted(f"{j}.residual" for j in JOINT_NAMES)
    assert df1[added].notna().to_numpy().mean() > 0.5  # computed, not an empty column
    pd.testing.assert_frame_equal(df1[df0.columns], df0)  # the other channels are unchanged
