"""The report on synthetic SCORES frames and truth: numbers, tables, files, errors."""

from __future__ import annotations

import base64
import html
import json
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rich.console import Console

from trajcheck.eval.report import (
    Panel,
    ReportError,
    RunTruth,
    build_report,
    channel_unit,
    print_summary,
    read_scores,
    render_panels,
    summarize,
    summary_json,
    truth_from_runs_table,
)

RATE_HZ = 100.0
DURATION_S = 6.0
T0_NS = 1_700_000_000_000_000_000


def _run_samples(run_id: str, flagged: tuple[float, float] | None, level: float) -> pd.DataFrame:
    t = np.arange(0.0, DURATION_S, 1 / RATE_HZ)
    score = np.full(t.shape, level)
    label = np.full(t.shape, "normal", dtype=object)
    if flagged is not None:
        m = (t >= flagged[0]) & (t <= flagged[1])
        score[m] = 10.0
        label[m] = "anomalous"
    label[:5] = "unknown"  # the first samples have too few training runs near them
    score[:5] = np.nan
    return pd.DataFrame(
        {
            "run_id": run_id,
            "t": t,
            "score": score,
            "label": label,
            "l_leg_kny.score": score,
            "l_leg_kny.label": label,
        }
    )


#: run_id -> (scenario, flagged interval or None, baseline score, verdict, statistic)
RUNS = {
    "train-0": ("normal", None, 1.0, "normal", 1.0),
    "normal-0": ("normal", None, 1.0, "normal", 1.5),
    "normal-1": ("normal", (4.0, 4.5), 1.0, "anomalous", 6.0),
    "mass-0": ("mass_x3", (2.0, 3.0), 2.0, "anomalous", 9.0),
    "mass-1": ("mass_x3", (2.5, 3.0), 2.0, "anomalous", 8.0),
    "fall-0": ("trip_fall", (3.5, 5.9), 2.0, "anomalous", 20.0),
}
#: Ground truth: anomalous intervals (s since the run's first sample) and the onset.
TRUTH_INTERVALS = {"mass-0": (1.0, 5.99), "mass-1": (1.0, 5.99), "fall-0": (3.0, 5.99)}


def _write_scores(root: Path) -> Path:
    scores = root / "SCORES"
    (scores / "samples").mkdir(parents=True)
    frames = [_run_samples(r, spec[1], spec[2]) for r, spec in RUNS.items()]
    pd.concat(frames).to_parquet(scores / "samples" / "part-0.parquet", index=False)
    runs = pd.DataFrame(
        {
            "run_id": list(RUNS),
            "verdict": [s[3] for s in RUNS.values()],
            "statistic": [s[4] for s in RUNS.values()],
            "threshold": 5.0,
            "first_anomaly_s": [s[1][0] if s[1] else None for s in RUNS.values()],
            "top_channels": [
                ["l_leg_kny.effort", "l_leg_hpy.effort"],
                [],
                ["r_leg_aky.position"],
                ["l_leg_kny.effort", "l_leg_kny.position"],
                ["l_leg_hpy.effort", "l_leg_aky.effort", "l_leg_kny.effort"],
                ["com.z", "l_leg_hpy.position"],
            ],
        }
    )
    runs.to_parquet(scores / "runs.parquet", index=False)
    (scores / "meta.json").write_text(json.dumps({"false_alarm_rate": 0.1, "lake": "LAKE"}))
    return scores


def _lake_runs() -> pd.DataFrame:
    rows = []
    for run_id, spec in RUNS.items():
        faults: list[dict[str, object]] = []
        intervals: list[list[int]] = []
        if spec[0] == "mass_x3":
            faults = [{"kind": "link_mass_scale", "link": "l_lleg", "value": 3.0}]
        if spec[0] == "trip_fall":
            faults = [{"kind": "obstacle", "onset_s": 3.0}]
        if run_id in TRUTH_INTERVALS:
            a, b = TRUTH_INTERVALS[run_id]
            intervals = [[T0_NS + int(a * 1e9), T0_NS + int(b * 1e9)]]
        truth = {
            "schema": "trajcheck.truth/1",
            "faults": faults,
            "anomalous_intervals_ns": intervals,
            "fall_start_ns": T0_NS + int(3.5e9) if spec[0] == "trip_fall" else None,
        }
        rows.append(
            {
                "run_id": run_id,
                "scenario": spec[0],
                "truth": json.dumps(truth),
                "fault_onset_s": TRUTH_INTERVALS.get(run_id, (None,))[0],
                "fall_start_s": 3.5 if spec[0] == "trip_fall" else None,
            }
        )
    return pd.DataFrame(rows)


@pytest.fixture
def scores_dir(tmp_path: Path) -> Path:
    return _write_scores(tmp_path)


@pytest.fixture
def truth() -> tuple[dict[str, RunTruth], dict[str, str]]:
    return truth_from_runs_table(_lake_runs(), dict.fromkeys(RUNS, T0_NS))


def test_truth_places_stamp_intervals_on_the_run_axis_and_maps_links_to_joints(
    truth: tuple[dict[str, RunTruth], dict[str, str]],
) -> None:
    truths, scenarios = truth
    assert scenarios["mass-0"] == "mass_x3"
    mass = truths["mass-0"]
    assert mass.anomalous
    assert mass.intervals_s[0] == pytest.approx((1.0, 5.99))
    assert mass.onset_s == pytest.approx(1.0)
    assert mass.fault_joints == ("l_leg_kny",)  # the l_lleg link hangs on the knee
    assert truths["fall-0"].fall
    assert truths["fall-0"].fault_joints == ()
    assert not truths["normal-0"].anomalous


def test_truth_errors_name_the_run() -> None:
    runs = _lake_runs()
    with pytest.raises(ReportError, match=r"run mass-0: .*first stamp is unknown"):
        truth_from_runs_table(runs, {})
    runs.loc[0, "truth"] = "{not json"
    with pytest.raises(ReportError, match="run train-0: truth is not valid JSON"):
        truth_from_runs_table(runs, dict.fromkeys(RUNS, T0_NS))


def test_summary_metrics_match_the_hand_counts(
    scores_dir: Path, truth: tuple[dict[str, RunTruth], dict[str, str]]
) -> None:
    summary = summarize(read_scores(scores_dir), *truth, exclude=["train-0"], n_boot=200)
    m = summary["metrics"]
    assert summary["n_anomalous"] == 4
    # Runs: 3 faulty all flagged; 2 held-out normal, one flagged (statistic 6 > 5).
    assert m["detection_rate"]["value"] == pytest.approx(1.0)
    assert m["false_alarm_rate"]["value"] == pytest.approx(0.5)
    assert m["false_alarm_rate"]["n"] == 2
    # One alarm in 2 normal runs of 5.99 s each (ptp of the sample times).
    hours = 2 * (DURATION_S - 1 / RATE_HZ) / 3600
    assert m["false_alarms_per_hour"]["hours"] == pytest.approx(hours)
    assert m["false_alarms_per_hour"]["value"] == pytest.approx(1 / hours)
    # Statistics: faulty 9, 8, 20 against normal 1.5, 6: every pair ordered.
    assert m["run_roc_auc"]["value"] == pytest.approx(1.0)
    # Samples: flagged inside truth: mass-0 2.0-3.0 (101), mass-1 2.5-3.0 (51), fall 3.5-5.9
    # (241); flagged outside: normal-1 4.0-4.5 (51). Truth positives: 500 + 500 + 300.
    tp, fp, pos = 101 + 51 + 241, 51, 500 + 500 + 300
    assert m["sample_precision"]["value"] == pytest.approx(tp / (tp + fp), abs=1e-9)
    assert m["sample_recall"]["value"] == pytest.approx(tp / pos, abs=1e-9)
    assert m["event_recall"]["value"] == pytest.approx(1.0)
    # Onsets 1.0, 1.0, 3.0; first flags 2.0, 2.5, 3.5 -> delays 1.0, 1.5, 0.5.
    assert m["time_to_detection_median_s"]["value"] == pytest.approx(1.0)
    assert m["time_to_detection_p90_s"]["value"] == pytest.approx(1.4)
    # Known joint on the two mass runs: l_leg_kny is first in one, third in the other.
    assert m["top1_attribution"]["value"] == pytest.approx(0.5)
    assert m["top3_attribution"]["value"] == pytest.approx(1.0)
    assert m["top1_attribution"]["n"] == 2
    cal = m["calibration"]
    assert cal["run_false_alarm"]["nominal"] == pytest.approx(0.1)  # from SCORES/meta.json
    assert cal["sample_exceedance"]["value"] == pytest.approx(51 / (2 * 595))
    assert m["unknown_samples"]["value"] == 5 * (len(RUNS) - 1)  # 5 per held-out run
    lo, hi = m["false_alarm_rate"]["ci"]
    assert lo <= 0.5 <= hi


def test_training_runs_are_shown_but_left_out_of_the_metrics(
    scores_dir: Path, truth: tuple[dict[str, RunTruth], dict[str, str]]
) -> None:
    with_train = summarize(read_scores(scores_dir), *truth, n_boot=50)
    without = summarize(read_scores(scores_dir), *truth, exclude=["train-0"], n_boot=50)
    assert with_train["metrics"]["false_alarm_rate"]["n"] == 3
    assert without["metrics"]["false_alarm_rate"]["n"] == 2
    assert [r["training"] for r in without["runs"] if r["run_id"] == "train-0"] == [True]


def test_without_truth_there_is_a_table_and_no_metrics(scores_dir: Path) -> None:
    summary = summarize(read_scores(scores_dir))
    assert summary["metrics"] is None
    assert {s["scenario"] for s in summary["scenarios"]} == {"?"}
    console = Console(record=True, width=160)
    print_summary(summary, console)
    assert "metrics not computed" in console.export_text()


def test_terminal_table_lists_every_run_with_its_verdict(
    scores_dir: Path, truth: tuple[dict[str, RunTruth], dict[str, str]]
) -> None:
    summary = summarize(read_scores(scores_dir), *truth, exclude=["train-0"], n_boot=50)
    console = Console(record=True, width=200)
    print_summary(summary, console)
    text = console.export_text()
    for run_id in RUNS:
        assert run_id in text
    assert "1.80x" in text  # statistic 9 as a multiple of its threshold 5
    assert "Detection rate" in text
    assert "False alarms per hour" in text


def test_summary_json_is_strict_json(
    scores_dir: Path, truth: tuple[dict[str, RunTruth], dict[str, str]]
) -> None:
    summary = summarize(read_scores(scores_dir), *truth, exclude=["train-0"], n_boot=20)
    doc = json.loads(summary_json(summary))
    assert doc["schema"] == "trajcheck.report/1"
    assert doc["metrics"]["detection_rate"]["value"] == 1.0
    assert "NaN" not in summary_json(summary)


class _Source:
    """A figure source drawing the run's own score as the curve, with two fake training runs."""

    def panels(self, run_id: str, channels: Sequence[str], flagged: pd.DataFrame) -> list[Panel]:
        t = flagged["t"].to_numpy()
        y = np.sin(t)
        mask = (flagged["label"] == "anomalous").to_numpy()
        model = (t, y, y - 0.1, y + 0.1)
        return [
            Panel(c, (t, y + 0.2 * mask), mask, [(t, y), (t, y + 0.01)], model) for c in channels
        ]


def test_report_files_are_self_contained(
    scores_dir: Path, truth: tuple[dict[str, RunTruth], dict[str, str]], tmp_path: Path
) -> None:
    report = build_report(
        scores_dir,
        tmp_path / "out",
        truth=truth[0],
        scenarios=truth[1],
        exclude=["train-0"],
        figure_source=_Source(),
        n_boot=20,
    )
    page = report.html.read_text()
    assert len(report.figures) == 4  # every flagged run
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(images) == 4
    assert base64.b64decode(images[0])[:8] == b"\x89PNG\r\n\x1a\n"
    # Nothing to fetch: no external scripts, styles or images; links stay inside the page.
    assert not re.search(r'(src|href)="(?!data:|#)', page)
    # Each flagged run's table row links to its figure, and every link lands on a figure.
    anchors = re.findall(r'<a href="#([^"]+)">([^<]+)</a>', page)
    flagged = [r["run_id"] for r in report.summary["runs"] if r["verdict"] == "anomalous"]
    assert sorted(name for _, name in anchors) == sorted(flagged)
    assert len(flagged) == 4
    ids = re.findall(r'<figure id="([^"]+)">', page)
    assert sorted(a for a, _ in anchors) == sorted(ids)
    md = report.markdown.read_text()
    assert "| mass_x3 | [mass-0](figures/mass-0.png) | anomalous |" in md
    for name in re.findall(r"\(figures/([^)]+)\)", md):
        assert (report.markdown.parent / "figures" / name).is_file()
    assert "Per-sample PR AUC" in md


def test_fall_figures_add_com_height_and_velocity(
    scores_dir: Path, truth: tuple[dict[str, RunTruth], dict[str, str]], tmp_path: Path
) -> None:
    asked: dict[str, list[str]] = {}

    class Recorder(_Source):
        def panels(
            self, run_id: str, channels: Sequence[str], flagged: pd.DataFrame
        ) -> list[Panel]:
            asked[run_id] = list(channels)
            return super().panels(run_id, channels, flagged)

    build_report(
        scores_dir,
        tmp_path / "out",
        truth=truth[0],
        scenarios=truth[1],
        figure_source=Recorder(),
        n_boot=10,
        max_channels=2,
    )
    assert asked["fall-0"] == ["com.z", "l_leg_hpy.position", "com.vz"]
    assert asked["mass-1"] == ["l_leg_hpy.effort", "l_leg_aky.effort"]


def test_read_scores_rejects_what_is_not_a_scores_folder(tmp_path: Path, scores_dir: Path) -> None:
    with pytest.raises(ReportError, match="no such SCORES folder"):
        read_scores(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ReportError, match=r"empty: runs.parquet is missing"):
        read_scores(empty)
    (empty / "runs.parquet").write_bytes(b"")
    with pytest.raises(ReportError, match="samples/ is missing"):
        read_scores(empty)
    (empty / "samples").mkdir()
    with pytest.raises(ReportError, match="cannot read the SCORES Parquet files"):
        read_scores(empty)
    runs = pd.read_parquet(scores_dir / "runs.parquet")
    runs.drop(columns=["threshold"]).to_parquet(scores_dir / "runs.parquet")
    with pytest.raises(ReportError, match=r"runs.parquet: missing column\(s\) threshold"):
        read_scores(scores_dir)
    runs.assign(verdict="maybe").to_parquet(scores_dir / "runs.parquet")
    with pytest.raises(ReportError, match="verdict must be one of normal, anomalous, unknown"):
        read_scores(scores_dir)
    runs.to_parquet(scores_dir / "runs.parquet")
    (scores_dir / "meta.json").write_text("{oops")
    with pytest.raises(ReportError, match=r"meta\.json: not valid JSON"):
        read_scores(scores_dir)


def test_figures_units_and_png() -> None:
    assert channel_unit("l_leg_kny.effort") == "N m"
    assert channel_unit("com.vz") == "m/s"
    assert channel_unit("com.z") == "m"
    t = np.linspace(0, 1, 50)
    png = render_panels([Panel("com.z", (t, t), t > 0.5)], "x")
    assert png[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="at least one panel"):
        render_panels([], "x")


def test_report_folder_that_cannot_be_created_is_an_error(scores_dir: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ReportError, match="cannot create the report folder"):
        build_report(scores_dir, blocker / "out", n_boot=5)


#: A scenario name as hostile as a file can make it: a cell rule, HTML, emphasis, a link, code,
#: strike-through, math, an entity, a backslash, a heading and a newline.
HOSTILE = "x | <script>alert(1)</script> *em* _u_ [a](http://evil) `c` ~~s~~ $m$ &amp; \\ #h\nnext"


def test_report_md_shows_text_from_files_as_text(
    truth: tuple[dict[str, RunTruth], dict[str, str]], tmp_path: Path
) -> None:
    from markdown_it import MarkdownIt

    from trajcheck.eval.report import markdown_page

    scores_dir = _write_scores(tmp_path / "we`ird <i>*x*</i>")
    truths, scenarios = truth
    hostile = {r: HOSTILE if s == "mass_x3" else s for r, s in scenarios.items()}
    summary = summarize(read_scores(scores_dir), truths, hostile, exclude=["train-0"], n_boot=20)
    md = markdown_page(summary, [("mass-0.png", f"Run mass-0 ({HOSTILE})", b"")])
    page = MarkdownIt("commonmark").enable(["table", "strikethrough"]).render(md)
    # The one link is the flagged run's row to its figure; hostile text makes none.
    own = '<a href="figures/mass-0.png">mass-0</a>'
    assert page.count("<a ") == page.count(own) == 1
    page = page.replace(own, "mass-0")
    for markup in ("<script", "<em>", "<strong>", "<a ", "<s>", "<i>", "<h1>#", "<h2>#"):
        assert markup not in page
    flat = HOSTILE.replace("\n", " ")
    rows = re.findall(r"<tr>\n(.*?)</tr>", page, re.S)
    cells = [[html.unescape(c) for c in re.findall(r"<t[dh]>(.*?)</t[dh]>", r)] for r in rows]
    from trajcheck.eval.report.summary import RUN_HEADERS

    # The runs table (header and one row per run): no `|` or newline split a cell.
    assert {len(c) for c in cells[: len(RUNS) + 1]} == {len(RUN_HEADERS)}
    assert [c[1] for c in cells if c[0] == flat] == ["mass-0", "mass-1"]
    assert f"{flat}: 2/2 anomalous" in html.unescape(page)
    codes = [html.unescape(c) for c in re.findall(r"<code>(.*?)</code>", page)]
    assert str(scores_dir) in codes
    assert page.count("<img ") == 1
    assert f"<p>Run mass-0 ({html.escape(flat, quote=False)})</p>" in page
    # report.html escapes the same text as HTML; the path keeps its backtick.
    from trajcheck.eval.report.pages import html_page

    doc = html_page(summary, [])
    assert "<script>alert" not in doc
    assert f"<code>{html.escape(str(scores_dir))}</code>" in doc


def test_terminal_table_shows_a_name_like_rich_markup_as_text(
    truth: tuple[dict[str, RunTruth], dict[str, str]], scores_dir: Path
) -> None:
    truths, scenarios = truth
    odd = {r: "[/] [bold]x[/bold]" if s == "mass_x3" else s for r, s in scenarios.items()}
    summary = summarize(read_scores(scores_dir), truths, odd, n_boot=20)
    console = Console(record=True, width=200)
    print_summary(summary, console)
    assert "[/] [bold]x[/bold]" in console.export_text()
