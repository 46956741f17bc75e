"""The per-run figure and `trajcheck plot`, on a small lake fitted and scored for real.

What a reader relies on: the score panel redraws the run statistic SCORES reports, every curve
is on the run's own time axis (the registration offset stated), flagged spans are spans, the
band's legend says its quantile, and `trajcheck plot` draws any run or says in one line why not.
"""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np
import pytest
from scored_inputs import Scored
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.report.detector_figures import DetectorFigures, score_panel
from trajcheck.eval.report.figures import flagged_spans
from trajcheck.eval.report.plot import plot_run
from trajcheck.eval.report.scores import read_scores
from trajcheck.ingest import Lake

runner = CliRunner()


def test_flagged_spans_merge_consecutive_samples_and_widen_lone_ones() -> None:
    t = np.arange(10) * 0.1
    f = np.array([0, 1, 1, 1, 0, 0, 1, 0, 1, 1], bool)
    spans = flagged_spans(t, f)
    np.testing.assert_allclose(spans, [(0.05, 0.35), (0.55, 0.65), (0.75, 0.95)])
    assert flagged_spans(t, np.zeros(10, bool)) == []


def test_the_score_panel_redraws_the_run_statistic_scores_reports(scored: Scored) -> None:
    scores = read_scores(scored.scores)
    det = Detector.load(scored.model, device="cpu")
    source = DetectorFigures(det, scored.lake)
    runs = scores.runs.set_index("run_id")
    for name in ("knee.parquet", "heldout.parquet"):
        rid = scored.ids[name]
        panel = score_panel(scores.samples[scores.samples["run_id"] == rid], source.smoothing)
        row = runs.loc[rid]
        # The panel's peak is the windowed statistic over its threshold, as runs.parquet has it
        # (to float32 rounding: SCORES keeps the sample scores as float32).
        expected = row["statistic_window"] / row["threshold_window"]
        assert np.nanmax(panel.window) == pytest.approx(expected, rel=1e-6)
        assert panel.t[0] == 0.0
    knee = runs.loc[scored.ids["knee.parquet"]]
    assert knee["verdict"] == "anomalous"


def test_channels_are_drawn_on_the_runs_own_time_axis(scored: Scored) -> None:
    scores = read_scores(scored.scores)
    det = Detector.load(scored.model, device="cpu")
    rid = scored.ids["knee.parquet"]
    samples = scores.samples[scores.samples["run_id"] == rid]
    (panel,) = DetectorFigures(det, scored.lake).panels(rid, ["l_leg_kny.effort"], samples)
    lake_run = Lake(scored.lake).read_run(rid, columns=["l_leg_kny.effort"])
    np.testing.assert_array_equal(panel.run[0], lake_run["t"].to_numpy())
    # The model is shifted by the run's offset: model time s is drawn at s - offset.
    offset = float(scores.runs.set_index("run_id").loc[rid, "offset_s"])
    s0 = det.curve_.s0
    assert panel.model[0][0] == pytest.approx(s0 - offset, abs=1e-9)
    # Training run r is drawn at scales_[r] t + offsets_[r] - offset.
    train0 = Lake(scored.lake).read_run(det.run_ids_[0], columns=["l_leg_kny.effort"])
    expected = det.scales_[0] * train0["t"].to_numpy() + det.offsets_[0] - offset
    np.testing.assert_allclose(panel.train[0][0], expected, atol=1e-6)
    assert panel.band_label == "model band: 99 % predictive interval (this channel alone)"
    # The left knee's test flags the samples after the fault's onset (1.1-1.2 s of run time),
    # hardly any before.
    t = panel.run[0]
    assert panel.flagged[t > 1.2].mean() > 0.5
    assert panel.flagged[t < 1.1].mean() < 0.05


def test_plot_draws_a_normal_run_by_its_file_name(scored: Scored, tmp_path: Path) -> None:
    out = tmp_path / "heldout.png"
    result = runner.invoke(app, ["plot", str(scored.scores), "heldout.parquet", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # By default, the channels that contributed most to its statistic (SCORES' top channels).
    runs = read_scores(scored.scores).runs.set_index("run_id")
    top = list(runs.loc[scored.ids["heldout.parquet"], "top_channels"])
    assert runs.loc[scored.ids["heldout.parquet"], "verdict"] == "normal"
    assert result.output == f"heldout.parquet: wrote {out} ({', '.join(top)})\n"


def test_plot_html_with_chosen_channels(scored: Scored, tmp_path: Path) -> None:
    rid = scored.ids["knee.parquet"]
    out = tmp_path / "knee.html"
    plot = plot_run(
        scored.scores, rid, channels=["l_leg_kny.effort", "r_leg_kny.position"], out=out
    )
    assert plot.channels == ["l_leg_kny.effort", "r_leg_kny.position"]
    page = out.read_text()
    assert page.count('src="data:image/png;base64,') == 1
    assert "knee.parquet" in page
    assert "anomalous" in page


NO_CHANNEL = r"Error: .*walk\.trajcheck: no channel 'l_leg_kny\.torque' in the model \(it has 6: "


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["no-such-run"], r"Error: .*scores: no run 'no-such-run' \(it has 9: "),
        (["knee.parquet", "--channels", "l_leg_kny.torque"], NO_CHANNEL),
        (["knee.parquet", "--out", "x.svg"], r"Error: x\.svg: the figure is written as \.png"),
    ],
)
def test_plot_user_errors_are_one_line(scored: Scored, args: list[str], message: str) -> None:
    result = runner.invoke(app, ["plot", str(scored.scores), *args])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1
    assert re.match(message, lines[0]), lines[0]


def test_report_links_the_flagged_run_to_its_figure(scored: Scored, tmp_path: Path) -> None:
    result = runner.invoke(app, ["report", str(scored.scores), "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    page = (tmp_path / "r" / "report.html").read_text()
    rid = scored.ids["knee.parquet"]
    assert f'<a href="#fig-{rid}">knee.parquet</a>' in page
    assert f'<figure id="fig-{rid}">' in page
    summary = json.loads(html.unescape(re.search(r'id="summary">(.*?)</script>', page, re.S)[1]))
    flagged = [r["run_id"] for r in summary["runs"] if r["verdict"] == "anomalous"]
    assert page.count("<figure id=") == len(flagged) >= 1
