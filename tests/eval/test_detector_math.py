"""The detector's maths as pure functions, against independent references."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats
from scipy.interpolate import make_smoothing_spline

from trajcheck.eval.detect.alignment import register_offset
from trajcheck.eval.detect.calibration import (
    first_alarm,
    run_mean_statistic,
    run_statistic,
    threshold_from_loo,
)
from trajcheck.eval.detect.curve import GridCurve, sample_curve
from trajcheck.eval.detect.groups import channel_groups, is_channel
from trajcheck.eval.detect.local_stats import (
    TAIL_KNOTS,
    calibrated_score,
    cell_sums,
    hotelling_quantile,
    local_stats,
    predictive_quantile,
    predictive_score,
    shrinkage_intensity,
    tail_counts,
    tail_table,
    wishart_dof,
)
from trajcheck.eval.detect.projection import group_curve, project


def _curve(fn, dfn, s0: float, s1: float, h: float) -> GridCurve:
    s = torch.arange(s0, s1 + h / 2, h, dtype=torch.float64)
    return GridCurve(s0, h, fn(s), dfn(s))


def _sine_curve(h: float = 0.002) -> GridCurve:
    """Two channels: sin(2 pi t) and 0.5 cos(2 pi t), on [0, 4] s."""
    w = 2 * np.pi
    return _curve(
        lambda s: torch.stack([torch.sin(w * s), 0.5 * torch.cos(w * s)], -1),
        lambda s: torch.stack([w * torch.cos(w * s), -0.5 * w * torch.sin(w * s)], -1),
        0.0,
        4.0,
        h,
    )


# -- curve --------------------------------------------------------------------------------------


def test_hermite_curve_is_exact_for_cubics() -> None:
    p = [0.3, -1.2, 0.7, 0.25]  # a0 + a1 s + a2 s^2 + a3 s^3
    curve = _curve(
        lambda s: (p[0] + p[1] * s + p[2] * s**2 + p[3] * s**3)[:, None],
        lambda s: (p[1] + 2 * p[2] * s + 3 * p[3] * s**2)[:, None],
        -1.0,
        2.0,
        0.1,
    )
    s = torch.tensor([-0.97, 0.0, 0.333, 1.05, 1.999], dtype=torch.float64)
    r, dr, ddr = curve.evaluate(s)
    np.testing.assert_allclose(r[:, 0], p[0] + p[1] * s + p[2] * s**2 + p[3] * s**3, atol=1e-12)
    np.testing.assert_allclose(dr[:, 0], p[1] + 2 * p[2] * s + 3 * p[3] * s**2, atol=1e-11)
    np.testing.assert_allclose(ddr[:, 0], 2 * p[2] + 6 * p[3] * s, atol=1e-9)


def test_sampled_spline_matches_the_spline_between_nodes(rng: np.random.Generator) -> None:
    t = np.sort(rng.uniform(0, 3, 400))
    y = np.sin(3 * t) + rng.normal(0, 0.05, t.size)
    spl = make_smoothing_spline(t, y, lam=1e-4)

    class Wrapped:
        def predict(self, s, derivative=0):
            f = spl.derivative(derivative) if derivative else spl
            return torch.as_tensor(f(np.asarray(s)))[:, None]

    curve = sample_curve(
        Wrapped(),
        t[0],
        t[-1],
        0.002,
        mean=torch.tensor([0.5]),
        scale=torch.tensor([2.0]),
    )
    s = np.linspace(t[0] + 0.01, t[-1] - 0.01, 997)
    r, dr, _ = curve.evaluate(torch.as_tensor(s))
    np.testing.assert_allclose(r[:, 0].numpy(), (spl(s) - 0.5) / 2.0, atol=1e-7)
    np.testing.assert_allclose(dr[:, 0].numpy(), spl.derivative()(s) / 2.0, atol=1e-4)


# -- projection ---------------------------------------------------------------------------------


def _brute_force(curve: GridCurve, t: float, alpha: np.ndarray, c: float, window: float):
    s = np.linspace(max(t - window, 0.0), min(t + window, 4.0), 200_001)
    r, _, _ = curve.evaluate(torch.as_tensor(s))
    f = c**2 * (s - t) ** 2 + ((r.numpy() - alpha) ** 2).sum(1)
    return s[f.argmin()], f.min()


def _project_one_group(
    curve: GridCurve,
    columns: torch.Tensor,
    mask: torch.Tensor,
    t: torch.Tensor,
    z: torch.Tensor,
    *,
    c: float,
    support: tuple[float, float],
) -> tuple[torch.Tensor, torch.Tensor]:
    """`project` with one group (columns, mask: (1, d)), time scale c, a 0.3 s window."""
    grouped = group_curve(curve, columns, mask)
    c_t = torch.tensor([c])
    return project(grouped, t, z, columns=columns, c=c_t, window_s=0.3, support=support)


def test_projection_finds_the_global_minimum_in_the_window(rng: np.random.Generator) -> None:
    curve = _sine_curve()
    columns = torch.tensor([[0, 1]])
    mask = torch.tensor([[True, True]])
    n = 60
    t = torch.as_tensor(rng.uniform(0.5, 3.5, n))
    # Samples near the curve (shifted in time) and far from it.
    shift = rng.normal(0, 0.08, n)
    r_true, _, _ = curve.evaluate(t + torch.as_tensor(shift))
    z = r_true + torch.as_tensor(rng.normal(0, 0.05, (n, 2)) * rng.choice([1, 10], (n, 1)))
    c = 3.0
    s, e = _project_one_group(curve, columns, mask, t, z, c=c, support=(0.0, 4.0))
    for i in range(n):
        s_ref, f_ref = _brute_force(curve, float(t[i]), z[i].numpy(), c, 0.3)
        f_got = c**2 * (float(s[i, 0]) - float(t[i])) ** 2 + float((e[i, 0] ** 2).sum())
        assert f_got <= f_ref + 1e-9
        assert abs(float(s[i, 0]) - s_ref) < 1e-4
    r_at_s, _, _ = curve.evaluate(s[:, 0])
    np.testing.assert_allclose(e[:, 0].numpy(), (z - r_at_s).numpy(), atol=1e-12)


def test_projection_where_the_robot_stands_still_returns_the_sample_time() -> None:
    curve = _curve(
        lambda s: torch.full((s.shape[0], 1), 0.7, dtype=torch.float64),
        lambda s: torch.zeros((s.shape[0], 1), dtype=torch.float64),
        0.0,
        2.0,
        0.01,
    )
    columns, mask = torch.tensor([[0]]), torch.tensor([[True]])
    t = torch.tensor([0.5, 1.0, 1.5], dtype=torch.float64)
    z = torch.tensor([[0.9], [0.7], [0.2]], dtype=torch.float64)
    s, e = _project_one_group(curve, columns, mask, t, z, c=2.0, support=(0.0, 2.0))
    np.testing.assert_allclose(s[:, 0].numpy(), t.numpy(), atol=1e-12)
    np.testing.assert_allclose(e[:, 0, 0].numpy(), [0.2, 0.0, -0.5], atol=1e-12)


def test_projection_ignores_missing_channels() -> None:
    curve = _sine_curve()
    columns, mask = torch.tensor([[0, 1]]), torch.tensor([[True, True]])
    t = torch.tensor([1.1, 2.3], dtype=torch.float64)
    r, _, _ = curve.evaluate(t)
    z = r.clone()
    z[0, 1] = float("nan")
    s, e = _project_one_group(curve, columns, mask, t, z, c=3.0, support=(0.0, 4.0))
    assert torch.isnan(e[0, 0, 1])
    assert not torch.isnan(e[0, 0, 0])
    np.testing.assert_allclose(s[:, 0].numpy(), t.numpy(), atol=1e-6)


# -- local statistics ---------------------------------------------------------------------------


def _window_reference(s, e, run, k, half, h=0.01):
    """Per-run window means and the pooled within-run covariance at node k, directly.

    s: (N,) times; e: (N, d) residuals; run: (N,) run index. Returns (means (n, d), within
    (d, d), cells per run (n,)) over the runs with samples in cells k - half .. k + half.
    """
    cell = np.round(s / h)
    sel = (cell >= k - half) & (cell <= k + half)
    means, scatter, total, cells = [], 0.0, 0, []
    for r in np.unique(run[sel]):
        x = e[sel & (run == r)]
        means.append(x.mean(0))
        scatter = scatter + (x - x.mean(0)).T @ (x - x.mean(0))
        total += len(x)
        cells.append(np.unique(cell[sel & (run == r)]).size)
    return np.array(means), scatter / total, np.array(cells)


def _runs_with_offsets(rng, R, n, sd_between, sd_within, d=2, rho=0.5):
    """R runs of n samples on [0, 1): a per-run offset (run to run) plus iid scatter."""
    C = np.full((d, d), rho) + (1 - rho) * np.eye(d)
    s = np.sort(rng.uniform(0, 1, (R, n)), axis=1).reshape(-1)
    b = rng.multivariate_normal(np.zeros(d), sd_between**2 * C, R)
    e = np.repeat(b, n, axis=0) + rng.multivariate_normal(np.zeros(d), sd_within**2 * C, R * n)
    return s, e, np.arange(R).repeat(n)


def _stats(s, e, run, R, **kw):
    sums = cell_sums(torch.as_tensor(s[:, None]), torch.as_tensor(e[:, None, :]),
                     torch.as_tensor(run), torch.ones(len(s), dtype=torch.float64), n_runs=R,
                     s0=0.0, h=0.01, n_cells=101)  # fmt: skip
    kw.setdefault("shrinkage", 0.0)
    kw.setdefault("floor", torch.full((1, e.shape[1]), 1e-9))
    return sums, local_stats(sums, bandwidth_s=0.05, **kw)


def test_local_stats_are_the_run_to_run_and_within_run_moments(rng: np.random.Generator) -> None:
    # docs/method.md §5.5: mean of the run means; (1 + 1/n) B + W; Nel-van der Merwe dof.
    R, n, d = 5, 400, 2
    s, e, run = _runs_with_offsets(rng, R, n, 0.7, 0.4)
    sums, st = _stats(s, e, run, R)
    k = 50
    means, within, cells = _window_reference(s, e, run, k, 5)
    B = np.cov(means.T, ddof=1)
    V1, V2 = (1 + 1 / R) * B, within
    np.testing.assert_allclose(st.mean[k, 0].numpy(), means.mean(0), atol=1e-12)
    np.testing.assert_allclose(st.cov[k, 0].numpy(), V1 + V2, atol=1e-12)
    np.testing.assert_allclose(st.precision[k, 0].numpy(), np.linalg.inv(V1 + V2), rtol=1e-9)

    def nel(v: np.ndarray) -> float:
        return float(np.trace(v @ v) + np.trace(v) ** 2)

    nu_w = float((cells - 1).sum())
    dof = nel(V1 + V2) / (nel(V1) / (R - 1) + nel(V2) / nu_w)
    assert st.dof[k, 0].item() == pytest.approx(dof, rel=1e-12)
    sat = (V1[1, 1] + V2[1, 1]) ** 2 / (V1[1, 1] ** 2 / (R - 1) + V2[1, 1] ** 2 / nu_w)
    assert st.dof_channel[k, 0, 1].item() == pytest.approx(sat, rel=1e-12)
    assert int(st.n_runs[k, 0]) == R
    # Leaving a run out is the same as never having had it.
    keep = run != 2
    run3 = np.where(run[keep] > 2, run[keep] - 1, run[keep])
    _, st3 = _stats(s[keep], e[keep], run3, R - 1)
    loo = local_stats(sums, bandwidth_s=0.05, shrinkage=0.0, floor=torch.full((1, d), 1e-9),
                      exclude=2)  # fmt: skip
    np.testing.assert_allclose(loo.cov.numpy(), st3.cov.numpy(), atol=1e-12)
    np.testing.assert_allclose(loo.dof.numpy(), st3.dof.numpy(), rtol=1e-12)
    assert int(loo.n_runs[k, 0]) == R - 1
    # A shift of the curve is a shift of every run's residuals: the mean moves, nothing else.
    delta = torch.tensor([0.3, -0.2], dtype=torch.float64).expand(101, 1, 2)
    moved = local_stats(sums, bandwidth_s=0.05, shrinkage=0.0, floor=torch.full((1, d), 1e-9),
                        shift=delta)  # fmt: skip
    _, ref = _stats(s, e + np.array([0.3, -0.2]), run, R)
    np.testing.assert_allclose(moved.mean.numpy(), ref.mean.numpy(), atol=1e-12)
    np.testing.assert_allclose(moved.cov.numpy(), ref.cov.numpy(), atol=1e-12)


@pytest.mark.parametrize(("sd_between", "sd_within"), [(1.0, 0.1), (0.3, 0.3), (0.05, 1.0)])
def test_sample_exceedance_is_nominal_whatever_the_run_to_run_share(
    rng: np.random.Generator, sd_between: float, sd_within: float
) -> None:
    # The old pooled Hotelling rule gave 0-0.05 % here against 1 %, moving with this ratio.
    R, hits, total = 8, 0, 0
    for _ in range(150):
        s, e, run = _runs_with_offsets(rng, R, 200, sd_between, sd_within)
        _, st = _stats(s, e, run, R)
        s2, e2, _ = _runs_with_offsets(rng, 20, 50, sd_between, sd_within)
        k = np.clip(np.round(s2 / 0.01).astype(int), 5, 95)
        u = e2 - st.mean[k, 0].numpy()
        d2 = np.einsum("ni,nij,nj->n", u, st.precision[k, 0].numpy(), u)
        sc = predictive_score(d2, st.dof[k, 0].numpy(), np.full(d2.shape, 2), 0.01)
        hits += int((sc > 1).sum())
        total += sc.size
    assert 0.006 < hits / total < 0.016, hits / total


def test_local_stats_count_only_runs_present_in_the_window() -> None:
    # Run 0 covers [0, 1], run 1 only [0, 0.4]: past 0.4 s one run supports the model.
    s = torch.cat([torch.linspace(0, 1, 101), torch.linspace(0, 0.4, 41)])[:, None]
    s = s.to(torch.float64)
    run = torch.cat([torch.zeros(101), torch.ones(41)]).long()
    e = torch.zeros(142, 1, 1, dtype=torch.float64)
    sums = cell_sums(s, e, run, torch.ones(142, dtype=torch.float64), n_runs=2, s0=0.0, h=0.01,
                     n_cells=101)  # fmt: skip
    st = local_stats(sums, bandwidth_s=0.03, shrinkage="auto", floor=torch.full((1, 1), 1e-4))
    assert st.n_runs[20, 0] == 2
    assert st.n_runs[80, 0] == 1
    # All residuals identical: the variance floor keeps the covariance invertible.
    np.testing.assert_allclose(st.cov[50, 0, 0, 0].item(), 1e-4)
    assert torch.isfinite(st.precision).all()


def test_missing_channels_use_pairwise_moments(rng: np.random.Generator) -> None:
    n = 2000
    e = torch.as_tensor(rng.normal(0, 1, (n, 1, 2)) * np.array([1.0, 3.0]))
    e[: n // 2, 0, 1] = float("nan")
    s = torch.full((n, 1), 0.5, dtype=torch.float64)
    sums = cell_sums(s, e, torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.float64),
                     n_runs=1, s0=0.0, h=0.01, n_cells=101)  # fmt: skip
    st = local_stats(sums, bandwidth_s=0.0, shrinkage=0.0, floor=torch.full((1, 2), 1e-9))
    full = e[:, 0, 0].numpy()
    half = e[n // 2 :, 0, 1].numpy()
    np.testing.assert_allclose(st.cov[50, 0, 0, 0].item(), full.var(), rtol=1e-10)
    np.testing.assert_allclose(st.cov[50, 0, 1, 1].item(), half.var(), rtol=1e-10)


def test_indefinite_pairwise_moments_are_made_positive_definite() -> None:
    # Three channels seen two at a time, each pair nearly collinear with a different sign:
    # the pairwise-present moments form an indefinite matrix.
    x = np.linspace(-1, 1, 300)
    e = np.full((900, 1, 3), np.nan)
    e[:300, 0, 0], e[:300, 0, 1] = x, x
    e[300:600, 0, 1], e[300:600, 0, 2] = x, x
    e[600:, 0, 0], e[600:, 0, 2] = x, -x
    s = torch.full((900, 1), 0.5, dtype=torch.float64)
    sums = cell_sums(s, torch.as_tensor(e), torch.zeros(900, dtype=torch.long),
                     torch.ones(900, dtype=torch.float64), n_runs=1, s0=0.0, h=0.01,
                     n_cells=101)  # fmt: skip
    floor = torch.full((1, 3), 1e-3)
    st = local_stats(sums, bandwidth_s=0.0, shrinkage=0.0, floor=floor)
    vals = torch.linalg.eigvalsh(st.cov[50, 0])
    assert vals.min().item() >= 1e-3 * (1 - 1e-9)
    u = torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    assert (u @ st.precision[50, 0] @ u).item() > 0
    # A negative distance (broken covariance) is unknown, never p = 1 (score 0).
    got = predictive_score(np.array([-0.5, 0.0]), np.array([20.0, 20.0]), np.array([3, 3]), 0.01)
    assert np.isnan(got[0])
    assert got[1] == 0.0


def test_wishart_dof_is_satterthwaite_and_exact_for_one_term() -> None:
    V = torch.tensor([[2.0, 0.5], [0.5, 1.0]], dtype=torch.float64)
    assert wishart_dof([(V, torch.tensor(7.0, dtype=torch.float64))]).item() == pytest.approx(7.0)
    a, b = torch.tensor([[3.0]], dtype=torch.float64), torch.tensor([[1.0]], dtype=torch.float64)
    nu = wishart_dof([(a, torch.tensor(4.0)), (b, torch.tensor(100.0))]).item()
    assert nu == pytest.approx(16.0 / (9.0 / 4.0 + 1.0 / 100.0), rel=1e-12)


def test_shrinkage_intensity_is_schafer_strimmer(rng: np.random.Generator) -> None:
    x = rng.multivariate_normal([0, 0, 0], [[1, 0.3, 0], [0.3, 1, 0.6], [0, 0.6, 1]], 12)
    n = len(x)
    z = (x - x.mean(0)) / x.std(0, ddof=1)
    w = z[:, :, None] * z[:, None, :]
    var_r = n / (n - 1) ** 3 * ((w - w.mean(0)) ** 2).sum(0)
    r = np.corrcoef(x.T)
    off = ~np.eye(3, dtype=bool)
    ref = min(var_r[off].sum() / (r[off] ** 2).sum(), 1.0)
    means = torch.as_tensor(x[:, None, None, :])
    got = shrinkage_intensity(means, torch.ones_like(means, dtype=torch.bool),
                              means.mean(0))  # fmt: skip
    assert got.item() == pytest.approx(ref, rel=1e-10)


def test_hotelling_quantile_is_the_predictive_quantile(rng: np.random.Generator) -> None:
    n, d, beta, reps = 10, 3, 0.05, 20000
    x = rng.normal(size=(reps, n, d))
    new = rng.normal(size=(reps, d))
    m = x.mean(1)
    S = np.einsum("rni,rnj->rij", x - m[:, None], x - m[:, None]) / (n - 1)
    u = new - m
    d2 = np.einsum("ri,ri->r", u, np.linalg.solve(S, u[..., None])[..., 0])
    q = float(hotelling_quantile(n, d, beta))
    assert abs((d2 > q).mean() - beta) < 0.006
    # Much wider than the chi-square with 10 runs; the same for many.
    assert q > 2 * stats.chi2.ppf(1 - beta, d)
    assert float(hotelling_quantile(100_000, d, beta)) == pytest.approx(
        stats.chi2.ppf(1 - beta, d), rel=1e-3
    )
    # d = 1 is the predictive Student t; and the (1 + 1/n) predictive_quantile at n - 1 dof.
    assert float(hotelling_quantile(n, 1, beta)) == pytest.approx(
        (1 + 1 / n) * stats.t.ppf(1 - beta / 2, n - 1) ** 2, rel=1e-12
    )
    assert float(hotelling_quantile(n, d, beta)) == pytest.approx(
        (1 + 1 / n) * float(predictive_quantile(n - 1, d, beta)), rel=1e-12
    )
    assert np.isinf(hotelling_quantile(3, 3, beta))


def test_predictive_score_is_one_at_the_quantile_and_dof_free_under_the_null(
    rng: np.random.Generator,
) -> None:
    dof = np.array([4.0, 5.5, 9.0, 39.0])
    d = np.array([3, 3, 3, 1])
    q = predictive_quantile(dof, d, 0.01)
    np.testing.assert_allclose(predictive_score(q, dof, d, 0.01), 1.0, rtol=1e-9)
    np.testing.assert_allclose(predictive_score(q * 0 + 0.0, dof, d, 0.01), 0.0, atol=1e-12)
    assert np.isnan(predictive_score(np.array([1.0]), np.array([2.0]), np.array([3]), 0.01))[0]
    # p is uniform whatever the dof: the mean score of null samples is 1 / ln(1 / beta).
    for runs in (5, 40):
        x = rng.normal(size=(20000, runs, 3))
        new = rng.normal(size=(20000, 3))
        m = x.mean(1)
        S = np.einsum("rni,rnj->rij", x - m[:, None], x - m[:, None]) / (runs - 1)
        u = new - m
        d2 = np.einsum("ri,ri->r", u, np.linalg.solve((1 + 1 / runs) * S, u[..., None])[..., 0])
        sc = predictive_score(d2, np.full(d2.shape, runs - 1.0), np.full(d2.shape, 3), 0.01)
        assert sc.mean() == pytest.approx(1 / np.log(100), rel=0.05)


# -- run decision -------------------------------------------------------------------------------


def test_run_statistic_is_the_max_windowed_mean_of_capped_scores() -> None:
    t = np.arange(200) * 0.01
    score = np.full(t.size, 0.2)
    score[100:110] = 50.0  # 0.1 s burst, capped at 10
    score[5] = np.nan  # unknown samples are left out
    st = run_statistic(t, score, window_s=0.195, cap=10.0)
    # A window centred on a sample holds 19 (edges between samples); at best all 10 burst
    # samples, capped at 10.
    assert st.value == pytest.approx((10 * 10 + 9 * 0.2) / 19)
    assert np.isnan(st.smoothed[5])
    thr = 2.0
    first = first_alarm(t, score, st.smoothed, thr, 0.195)
    assert first == pytest.approx(t[100])
    assert np.isnan(first_alarm(t, score, st.smoothed, 20.0, 0.195))


def test_first_alarm_is_located_by_the_crossing_groups_own_samples() -> None:
    # Group 0 is over the sample threshold here and there (as some of tens of normal groups
    # are at many samples); group 1 carries a burst from t = 1.0 s, the alarm's evidence.
    t = np.arange(300) * 0.01
    score = np.full((t.size, 2), 0.2)
    score[::7, 0] = 1.5
    score[100:120, 1] = 8.0
    st = run_statistic(t, score, window_s=0.195, cap=10.0)
    thr = 2.0
    per_sample = score.max(1)
    early = first_alarm(t, per_sample, st.smoothed, thr, 0.195)
    assert early < 0.95  # any sample over 1 in the first window over thr: group 0's noise
    first = first_alarm(t, per_sample, st.smoothed, thr, 0.195, group_score=score, cap=10.0)
    assert first == pytest.approx(1.0)
    assert np.isnan(
        first_alarm(t, per_sample, st.smoothed, 20.0, 0.195, group_score=score, cap=10.0)
    )


def test_run_mean_statistic_finds_a_persistent_small_deviation() -> None:
    score = np.full((1000, 3), 0.2)
    score[:, 1] = 0.6  # a little high everywhere: no window stands out, the mean does
    score[500:505, 2] = 30.0  # a brief spike, capped
    score[:10, 0] = np.nan
    value, g = run_mean_statistic(score, cap=10.0)
    assert g == 1
    assert value == pytest.approx(0.6)
    assert run_mean_statistic(np.full((5, 2), np.nan), cap=10.0) == (0.0, -1)


def test_threshold_from_loo_is_the_rank_or_the_lognormal_bound_without_a_margin(
    rng: np.random.Generator,
) -> None:
    # docs/method.md §6.3: one statistic; 10 runs cannot rank 5 % (1/11 > 5 %): the log-normal
    # predictive bound exp(m + t_9(0.95) sd sqrt(1 + 1/10)); 19 runs can: the largest value.
    loo = np.array([0.02, 0.1, 0.3, 0.5, 1.0, 1.2, 0.04, 0.6, 0.08, 0.9])
    logs = np.log(loo)
    bound = np.exp(logs.mean() + stats.t.ppf(0.95, 9) * logs.std(ddof=1) * np.sqrt(1.1))
    assert threshold_from_loo(loo, 0.05) == pytest.approx(bound, rel=1e-12)
    assert threshold_from_loo(loo, 0.05, margin=1.5) == pytest.approx(1.5 * bound, rel=1e-12)
    nineteen = rng.lognormal(-1.0, 0.3, size=19)
    assert threshold_from_loo(nineteen, 0.05) == nineteen.max()
    assert threshold_from_loo(nineteen, 0.10) == np.sort(nineteen)[-2]  # k = 2 of 20


# -- alignment and groups -----------------------------------------------------------------------


def test_registration_recovers_a_time_shift_despite_a_fault(rng: np.random.Generator) -> None:
    curve = _sine_curve()
    t = np.sort(rng.uniform(0, 3.2, 800))
    t -= t[0]
    true = 0.237
    r, _, _ = curve.evaluate(torch.as_tensor(t + true))
    z = r.numpy() + rng.normal(0, 0.02, r.shape)
    z[t > 2.4, 0] += 5.0  # a gross fault in the last quarter
    got = register_offset(
        curve, torch.as_tensor(t), torch.as_tensor(z), max_offset_s=0.6, support=(0.0, 4.0)
    )
    assert abs(got - true) < 1e-3


def test_channel_groups_follow_the_lake_names() -> None:
    cols = ["t", "l_leg_kny.effort", "l_leg_kny.position", "com.vx", "com.x", "com.y",
            "l_leg_kny.velocity", "run_id", "com.z", "foo.bar"]  # fmt: skip
    assert [c for c in cols if is_channel(c)] == [*cols[1:7], "com.z"]
    assert channel_groups(cols) == [
        ("l_leg_kny", ["l_leg_kny.position", "l_leg_kny.velocity", "l_leg_kny.effort"]),
        ("com_velocity", ["com.vx"]),
        ("com", ["com.x", "com.y", "com.z"]),
    ]


# -- the leave-one-out tail table (docs/method.md §5.5) -----------------------------------------


def test_tail_table_maps_p_to_the_share_of_leave_one_out_samples_as_extreme(
    rng: np.random.Generator,
) -> None:
    beta = 0.01
    # The model's p is 10x too small in the tail: P(p < a) = 10 a for a < 0.01.
    u = rng.uniform(size=(200_000, 2))
    p = np.where(u < 0.1, u / 10, u)
    p[:, 1] = u[:, 1]  # group 1 is calibrated already
    score = np.log(p) / np.log(beta)
    score[:5, 0] = np.nan  # unknown samples are not counted
    halves = [tail_counts(score[:100_000], beta), tail_counts(score[100_000:], beta)]
    counts = halves[0][0] + halves[1][0]
    known = halves[0][1] + halves[1][1]
    np.testing.assert_array_equal(known, [199_995, 200_000])
    table = tail_table(counts, known)
    assert table[0, 0] == 0.0  # p <= 1: every sample
    assert np.all(np.diff(table, axis=1) <= 0)  # monotone
    # Past the deepest knot a sample reached: the model's p times the ratio there, not flat.
    lk = np.log(TAIL_KNOTS)
    last = int(np.flatnonzero(counts[1] > 0).max())
    assert last < TAIL_KNOTS.size - 1
    np.testing.assert_allclose(table[1, last:] - table[1, last], lk[last:] - lk[last])
    knot = int(np.flatnonzero(np.isclose(TAIL_KNOTS, 1e-3))[0])
    want = np.log((np.sum(score[:, 0] >= 1.5 - 1e-12) + 1) / (known[0] + 1))
    assert table[0, knot] == pytest.approx(want, rel=1e-12)
    fresh = rng.uniform(size=(200_000, 2))
    new = np.log(np.where(fresh < 0.1, fresh / 10, fresh)) / np.log(beta)
    new[:, 1] = np.log(fresh[:, 1]) / np.log(beta)
    cal = calibrated_score(new, table, beta)
    for a in (0.01, 0.001):
        share = (cal > np.log(a) / np.log(beta)).mean(0)
        np.testing.assert_allclose(share, a, rtol=0.3)  # the model alone: 10x
    # Order and unknowns are kept; beyond the last knot the model's slope.
    assert np.all(np.diff(calibrated_score(np.array([[1.0], [3.0], [4.0], [50.0]]),
                                           table[:1], beta)[:, 0]) > 0)  # fmt: skip
    assert np.isnan(calibrated_score(np.array([[np.nan]]), table[:1], beta)[0, 0])
    deep = calibrated_score(np.array([[10.0], [20.0]]), table[:1], beta)[:, 0]
    assert deep[1] - deep[0] == pytest.approx(10.0, rel=1e-9)
    # With nothing known the table is the identity.
    ident = tail_table(np.zeros((1, TAIL_KNOTS.size)), np.array([0]))
    np.testing.assert_allclose(ident[0], np.log(TAIL_KNOTS))


def test_tail_table_holds_where_the_model_is_off_by_far_more_than_its_last_decades(
    rng: np.random.Generator,
) -> None:
    """A gait group's leave-one-out samples reach p = 1e-20 and beyond (a run ending in another
    posture): the table must cover them, or every alpha below the share at its deepest knot is
    read off the model's own tail (a table to 1e-6 gave 2e-3 here at the nominal 1e-3)."""
    beta = 0.01

    def model_p(n: int) -> np.ndarray:
        u = rng.uniform(size=(n, 1))
        # 20 % of the samples: p = u^3 (P(p <= a) = a^(1/3)), so P(p <= 1e-6) = 2e-3.
        return np.where(rng.uniform(size=(n, 1)) < 0.2, u**3, u)

    train = np.log(model_p(400_000)) / np.log(beta)
    counts, known = tail_counts(train, beta)
    brute = (np.nan_to_num(train)[:, :, None] >= np.log(TAIL_KNOTS[::40]) / np.log(beta)).sum(0)
    np.testing.assert_array_equal(counts[:, ::40], brute)
    table = tail_table(counts, known)
    cal = calibrated_score(np.log(model_p(400_000)) / np.log(beta), table, beta)
    for a in (0.01, 0.001, 0.0001):
        share = float((cal > np.log(a) / np.log(beta)).mean())
        assert share == pytest.approx(a, rel=0.3)
