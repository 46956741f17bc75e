"""`trajcheck export SCORES --mcap OUT.mcap`: read back with rosbags, on the log's own clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scored_inputs import Scored
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.report.mcap_export import MCAP_TOPICS, flagged_intervals
from trajcheck.eval.report.scores import read_scores
from trajcheck.ingest import Lake

runner = CliRunner()


def _read(path: Path) -> dict[str, list[tuple[int, str, object]]]:
    """topic -> [(log ns, msgtype, message)] of an MCAP file, via rosbags."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    out: dict[str, list[tuple[int, str, object]]] = {}
    with Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            out.setdefault(conn.topic, []).append((stamp, conn.msgtype, msg))
    return out


def test_flagged_intervals_are_maximal_runs_of_flagged_samples() -> None:
    f = np.array([1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    assert flagged_intervals(np.arange(9.0), f) == [(0, 1), (4, 4), (6, 8)]


def test_one_run_exports_scores_labels_and_intervals_on_the_logs_clock(
    scored: Scored, tmp_path: Path
) -> None:
    out = tmp_path / "knee_scores.mcap"
    result = runner.invoke(
        app, ["export", str(scored.scores), "--run", "knee.parquet", "--mcap", str(out)]
    )
    assert result.exit_code == 0, result.output
    rid = scored.ids["knee.parquet"]
    samples = read_scores(scored.scores).samples
    samples = samples[samples["run_id"] == rid].sort_values("t")
    label = samples["label"].astype(str).to_numpy()
    intervals = flagged_intervals(samples["t"].to_numpy(), label == "anomalous")
    assert f"exported 1 run(s), {len(intervals)} flagged interval(s)" in result.output
    topics = _read(out)
    stamps = Lake(scored.lake).read_run(rid, columns=[])["t_ns"].to_numpy()
    # The score: one Float64 per sample at the sample's stamp in the original log.
    score = topics["/trajcheck/score"]
    assert {m[1] for m in score} == {MCAP_TOPICS["score"]}
    np.testing.assert_array_equal([m[0] for m in score], stamps)
    np.testing.assert_allclose(
        [m[2].data for m in score], samples["score"].to_numpy(float), equal_nan=True
    )
    # The top channels' joint has its own score topic.
    assert "/trajcheck/l_leg_kny/score" in topics
    # The label at every change.
    changes = [(m[0], m[2].data) for m in topics["/trajcheck/label"]]
    assert changes[0] == (stamps[0], label[0])
    assert len(changes) == 1 + int((label[1:] != label[:-1]).sum())
    # One ERROR status at each interval's start, one OK at its end.
    anomalies = topics["/trajcheck/anomalies"]
    starts = [m for m in anomalies if m[2].status[0].level == 2]
    assert len(starts) == len(intervals) >= 1
    a, b = intervals[0]
    first = starts[0][2]
    assert starts[0][0] == stamps[a]
    assert first.header.stamp.sec * 10**9 + first.header.stamp.nanosec == stamps[a]
    values = {kv.key: kv.value for kv in first.status[0].values}
    assert int(values["end_ns"]) == stamps[b]
    assert first.status[0].hardware_id == rid
    assert sum(m[2].status[0].level == 0 for m in anomalies) == len(intervals)
    (verdict,) = topics["/trajcheck/verdict"]
    assert verdict[2].status[0].level == 2
    assert verdict[2].status[0].message.startswith("anomalous: run statistic ")


def test_several_runs_get_a_namespace_each_and_errors_are_one_line(
    scored: Scored, tmp_path: Path
) -> None:
    out = tmp_path / "all.mcap"
    result = runner.invoke(app, ["export", str(scored.scores), "--mcap", str(out)])
    assert result.exit_code == 0, result.output
    topics = _read(out)
    for rid in scored.ids.values():
        assert f"/trajcheck/{rid}/score" in topics
    bad = runner.invoke(
        app, ["export", str(scored.scores), "--run", "nope", "--mcap", str(tmp_path / "x.mcap")]
    )
    assert bad.exit_code == 1
    assert bad.output.startswith("Error: ")
    assert "no run 'nope'" in bad.output
    assert len(bad.output.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["all.mcap"]  # no temporary left
