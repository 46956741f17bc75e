"""The fit's projection of training samples: the compiled loops (`projection.project_cpu`, what
`Detector.fit` runs on the CPU) against the torch path (`projection.project`), on the same
model and samples, missing channels, samples off the support and far from the curve (the
coarse search) included.

Both take the same steps, but each keeps a Newton step only where it lowers the objective f,
and where a step changes f by rounding alone (f is flat at its minimum: s is only defined to
~sqrt(eps) there) one path may keep it and the other not: projected times then differ by a few
1e-9 s and residuals by r' times that (measured: 3.2e-9 s, 2.2e-8 standardised units), while
f itself agrees to 1e-12 relative: both are the minimum."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from lake_inputs import write_wide_run

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.detect.projection import project, project_cpu
from trajcheck.eval.engines.local import fit_lake
from trajcheck.ingest import Lake, ingest_paths


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Detector, Path]:
    rng = np.random.default_rng(23)
    src = tmp_path_factory.mktemp("src")
    for i in range(7):
        write_wide_run(src / f"normal{i}.parquet", rng, scenario="normal")
    write_wide_run(src / "fault.parquet", rng, scenario="fault", knee=25.0)
    lake = tmp_path_factory.mktemp("lake") / "lake"
    ingest_paths([src], lake, strict=True)
    return fit_lake(lake, where={"scenario": "normal"}, device="cpu"), lake


def test_compiled_projection_equals_the_torch_path(fitted: tuple[Detector, Path]) -> None:
    det, lake = fitted
    m = det.scoring_model_
    lk = Lake(lake)
    rng = np.random.default_rng(5)
    worst_s = worst_e = worst_f = 0.0
    coarse = 0
    for rid in lk.run_ids():
        df = lk.read_run(rid, det.channels_)
        y = df[det.channels_].to_numpy(np.float64, na_value=np.nan, copy=True)
        y[::7, 1] = np.nan  # partial groups
        y[rng.random(y.shape) < 0.02] = np.nan
        y[::11] += rng.normal(0, 2.0, y[::11].shape) * m.scale.numpy()  # far off the curve
        # Model times shifted past both ends of the support, as an unregistered run can be.
        t = torch.tensor(df["t"].to_numpy() + rng.uniform(-0.4, 0.4))
        z = (torch.tensor(y) - m.mean) / m.scale
        kw = {
            "columns": m.columns,
            "c": m.c,
            "window_s": m.window_s,
            "support": m.support,
            "n_grid": m.n_grid,
        }
        s_ref, e_ref = project(m.grouped, t, z, **kw)
        s_got, e_got = project_cpu(m.grouped, t, z, **kw)
        assert s_got.shape == s_ref.shape
        assert e_got.shape == e_ref.shape
        assert torch.equal(torch.isnan(e_got), torch.isnan(e_ref))
        worst_s = max(worst_s, float((s_got - s_ref).abs().max()))
        worst_e = max(worst_e, float(torch.nan_to_num((e_got - e_ref).abs()).max()))
        coarse += int(((s_ref - t[:, None]).abs() > 0.05).sum())
        f_ref, f_got = (_objective(m, t, z, s) for s in (s_ref, s_got))
        worst_f = max(worst_f, float(((f_got - f_ref).abs() / f_ref.clamp(min=1e-12)).max()))
    assert coarse > 100  # the comparison covers pairs the coarse grid moved
    assert worst_f <= 1e-12, worst_f
    assert worst_s <= 1e-8, worst_s
    assert worst_e <= 1e-7, worst_e


def _objective(m, t: torch.Tensor, z: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """f(s) = c^2 (s - t)^2 + ||r(s) - alpha||^2 over the present members: (N, G)."""
    r = m.grouped.evaluate(s)[0]
    alpha = z[:, m.columns]
    w = ~torch.isnan(alpha) & m.mask[None]
    res = torch.where(w, r - torch.nan_to_num(alpha), 0.0)
    return m.c**2 * (s - t[:, None]) ** 2 + (res * res).sum(-1)
