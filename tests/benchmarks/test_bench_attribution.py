"""Attribution study (`make bench`; an hour or more on 2 shared cores): is the joint at fault
named first (docs/method.md §7)?

Simulates (or reuses, TRAJCHECK_BENCH_ATTR_CACHE) normal training and held-out walks, trip
falls and joint-level faults with new seeds (`attribution_study.FAULTS`: link mass x1.5 and x3
on both shanks and the left thigh, damping and friction on a knee and an ankle, encoder biases on
a hip and a knee, effort gains on a knee and a hip), ingests them with the torque residuals,
fits the detector on the training walks and scores the rest. Prints per fault: detected k/n,
faulty joint first in `top_joints` (the fault hypotheses) k, in the top 3 k, against the
ranking by the cause channels' excess alone (ex1, ex3: `rank_joints`) and the channel ranking
(ch1, ch3: `top_channels`, its first channel's joint); the held-out normal runs flagged
against the nominal rate; and the falls' first alarm against their fall start.

    TRAJCHECK_BENCH_ATTR_CACHE=/path/folder   # simulated runs, lake and model kept here
    TRAJCHECK_BENCH_ATTR_RUNS=5               # runs per fault
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import attribution_study as study


def _joint_of(channel: str) -> str:
    return channel.rsplit(".", 1)[0]


def _excess_ranking(r: dict[str, object], channels: list[str]) -> list[str]:
    """The joints by their cause channels' excess alone (`rank_joints`, the ranking before the
    fault hypotheses, and what top_joints gives without residual channels)."""
    from trajcheck.eval.detect.attribution import rank_joints

    ex, t = r["excess"], r["t_rows"]
    return [e.joint for e in rank_joints(ex, channels, np.ones(len(t), bool), t)]


def _table(rows: list[dict[str, object]], channels: list[str]) -> tuple[str, dict[str, int]]:
    truth = {name: joint for name, _, _, _, joint in study.FAULTS}
    lines = [f"{'fault':16s} {'det':>5s} {'top1':>4s} {'top3':>4s} {'ex1':>4s} {'ex3':>4s} "
             f"{'ch1':>4s} {'ch3':>4s}"]  # fmt: skip
    total = dict.fromkeys(("n", "det", "top1", "top3", "ex1", "ex3", "ch1", "ch3"), 0)
    for name in truth:
        rs = [r for r in rows if r["scenario"] == name]
        det = [r for r in rs if r["verdict"] == "anomalous"]
        j = truth[name]
        ex = [_excess_ranking(r, channels) for r in det]
        k = {
            "n": len(rs),
            "det": len(det),
            "top1": sum(list(r["top_joints"])[:1] == [j] for r in det),
            "top3": sum(j in list(r["top_joints"])[:3] for r in det),
            "ex1": sum(e[:1] == [j] for e in ex),
            "ex3": sum(j in e[:3] for e in ex),
            "ch1": sum([_joint_of(c) for c in r["top_channels"]][:1] == [j] for r in det),
            "ch3": sum(j in [_joint_of(c) for c in r["top_channels"]][:3] for r in det),
        }
        for key, v in k.items():
            total[key] += v
        d = k["det"]
        lines.append(
            f"{name:16s} {d:2d}/{k['n']:<2d} {k['top1']:2d}/{d} {k['top3']:2d}/{d} "
            f"{k['ex1']:2d}/{d} {k['ex3']:2d}/{d} {k['ch1']:2d}/{d} {k['ch3']:2d}/{d}"
        )
    return "\n".join(lines), total


def test_bench_attribution(tmp_path: Path) -> None:
    pytest.importorskip("pinocchio", reason="the physics extra (pin) is not installed")
    from trajcheck.ingest import ingest_paths

    cache = Path(os.environ.get("TRAJCHECK_BENCH_ATTR_CACHE", tmp_path))
    t0 = time.perf_counter()
    for label, paths in study.simulate_study(cache / "sim").items():
        ingest_paths(paths, cache / "lake", strict=True, residuals=True)
        print(f"\n{label}: {len(paths)} runs ({time.perf_counter() - t0:.0f} s)")
    det = study.fit_detector(cache / "lake", cache / "det_new.tcm", residuals=True)
    print(f"fitted ({time.perf_counter() - t0:.0f} s)")
    scored = {s: study.score_set(det, study.lake_runs(cache / "lake", s))
              for s in ("held", "fall", "fault")}  # fmt: skip
    lake_truth = study.lake_truth(cache / "lake")
    for rows in scored.values():
        for r in rows:
            r.update(lake_truth[r["run_id"]])
    text, total = _table(scored["fault"], det.channels_)
    print(text)
    held = scored["held"]
    flagged = sum(r["verdict"] == "anomalous" for r in held)
    print(f"held-out normal flagged: {flagged}/{len(held)} (nominal rate {det.false_alarm_rate})")
    for r in scored["fall"]:
        print(f"fall: first alarm {r['first_anomaly_s']:.3f} s, fall starts "
              f"{r['fall_start_s']:.3f} s")  # fmt: skip
    assert total["det"] > 0
    assert total["top1"] >= 0.9 * total["det"], text
    assert all(np.isfinite(r["first_anomaly_s"]) for r in scored["fall"])
