"""Sufficient statistics of samples on knots: exact ties, or M cells of the time axis.

Replacing the samples of one knot by their summed weight and weighted mean value changes the
penalised least-squares objective only by a constant, so the fit is exact for ties (docs/method.md
§2.7). On the scalable path each cell of the time axis becomes two pseudo-samples that
keep the cell's sums of w, w t, w t^2, w y and w t y (`_two_point_cells`): for a fit that is
quadratic within a cell the objective changes only by a constant. The spline is cubic within a
cell, so the error in the fit is second order in the cell width, as measured (halving the cells
divides the deviation from the exact spline by ~4; tests/model/test_binned.py). (One knot per
cell at the mean time, the obvious reduction, moves noisy samples in time and was measured ~10x
less accurate at the same number of knots.) Binning is only used where a caller asks for cells:
the exact path (`knots=None`) is O(N) at any size (docs/method.md §2.9).
Channels with their own missing samples share the cell's times (from the row weights, the
largest weight of a sample's channels) and keep their own values, weights and slopes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Binned:
    """Knots and per-knot statistics.

    knots: (K,) s, strictly increasing; W: (K, C) summed weights; Y: (K, C) weighted means (0
    where W is 0); n_raw: (C,) raw samples with positive weight; rss_within: (C,) weighted
    scatter that stays whatever the spline through the knots does (see `bin_samples`).
    """

    knots: torch.Tensor
    W: torch.Tensor
    Y: torch.Tensor
    n_raw: torch.Tensor
    rss_within: torch.Tensor


def _sums(index: torch.Tensor, K: int, values: torch.Tensor) -> torch.Tensor:
    out = torch.zeros((K, *values.shape[1:]), dtype=values.dtype, device=values.device)
    return out.index_add_(0, index, values)


def bin_samples(
    t: torch.Tensor, Y: torch.Tensor, w: torch.Tensor, cells: int | None, scatter: bool = True
) -> Binned:
    """Reduce samples to knots.

    t: (N,) s; Y: (N, C) with zeros where w is 0; w: (N, C), or (N, 1) when every channel
    shares the weights, >= 0; cells: None for one knot per distinct time (exact), else the
    number of equal cells over [min t, max t] (empty cells are dropped). scatter: also compute
    rss_within (only GCV needs it; 0 otherwise). rss_within is what the reduction removes from
    the weighted residual sum of squares, so that binned GCV sees the raw one: on the exact path
    the scatter of tied samples about their mean; on the cell path (`_two_point_cells`) each
    cell's weighted scatter about its weighted straight line in time, summed over cells.
    """
    row_w = w.amax(1)
    keep = row_w > 0
    if not bool(keep.all()):
        t, Y, w, row_w = t[keep], Y[keep], w[keep], row_w[keep]
    if cells is not None:
        return _two_point_cells(t, Y, w, row_w, cells, scatter)
    return _exact_knots(t, Y, w, scatter)


def _exact_knots(t: torch.Tensor, Y: torch.Tensor, w: torch.Tensor, scatter: bool) -> Binned:
    """One knot per distinct time: summed weights, weighted means, scatter of the ties.

    Distinct times are the knots as they are, sorted (no sums); W is then a view of w (stride 0
    across channels when they share the weights).
    """
    C = Y.shape[1]
    n_raw = (w > 0).sum(0).to(t.dtype).expand(C)
    if t.shape[0] > 1 and not bool((t[1:] > t[:-1]).all()):
        order = torch.argsort(t)
        if bool((t[order[1:]] > t[order[:-1]]).all()):  # distinct, only unsorted (pooled runs)
            t, Y, w = t[order], Y[order], w[order]
    if t.shape[0] < 2 or bool((t[1:] > t[:-1]).all()):
        zero = torch.zeros(C, dtype=t.dtype, device=t.device)
        return Binned(knots=t, W=w.expand(t.shape[0], C), Y=Y, n_raw=n_raw, rss_within=zero)
    unit = w.shape[1] == 1 and bool((w == 1).all())
    knots, index = torch.unique(t, sorted=True, return_inverse=True)
    K = knots.shape[0]
    Wk = _sums(index, K, w)
    wY = Y if unit else w * Y
    if scatter:
        # Centred values: the scatter sums below cancel less.
        mean_y = wY.sum(0) / torch.clamp(w.sum(0), min=1e-300)
        Yc = Y - mean_y
        wY = Yc if unit else w * Yc
    Sy = _sums(index, K, wY)
    Ybar = torch.where(Wk > 0, Sy / torch.clamp(Wk, min=1e-300), 0.0)
    if not scatter:
        W_out = Wk.expand(K, C).contiguous()
        zero = torch.zeros(C, dtype=t.dtype, device=t.device)
        return Binned(knots=knots, W=W_out, Y=Ybar, n_raw=n_raw, rss_within=zero)
    Syy = _sums(index, K, wY * Yc)
    rss_within = torch.clamp(Syy - Wk * Ybar * Ybar, min=0.0).sum(0)  # scatter of the ties
    Ymean = torch.where(Wk > 0, Ybar + mean_y[None, :], 0.0)
    return Binned(
        knots=knots,
        W=Wk.expand(K, C).contiguous(),
        Y=Ymean,
        n_raw=n_raw,
        rss_within=rss_within.expand(C).contiguous(),
    )


def _cell_index(t: torch.Tensor, cells: int) -> tuple[torch.Tensor, int, torch.Tensor]:
    """(index (N,) of each sample's non-empty cell, K non-empty cells, cell width s).

    `cells` equal cells over [min t, max t]; empty cells are dropped, so index runs 0..K-1
    in time order.
    """
    lo, hi = t.min(), t.max()
    width = torch.clamp((hi - lo) / cells, min=1e-300)
    raw = torch.clamp(((t - lo) / width).floor().long(), 0, cells - 1)
    used = torch.bincount(raw, minlength=cells) > 0  # O(N), no sort
    K = int(used.sum())
    return (torch.cumsum(used, 0) - 1)[raw], K, width


@dataclass(frozen=True)
class CellMoments:
    """Additive sums of samples over cells (`cell_moments`): the sums of two sample sets on the
    same cells are the sums of their union, so a leave-one-run-out reduction is a sum over the
    other runs' moments.

    centre: (K,) s, each cell's reference time; width: the cells' width, s. Row sums (K,) over
    samples of the row weight v: V = sum v, Vt = sum v dt, Vtt = sum v dt^2 (dt = t - centre).
    Channel sums (K, C): W = sum w, St = sum w dt, Stt = sum w dt^2, Sy = sum w y,
    Sty = sum w dt y, Syy = sum w y^2 (y centred by `mean_y` (C,)); n_raw (C,) samples.
    """

    centre: torch.Tensor
    width: float
    V: torch.Tensor
    Vt: torch.Tensor
    Vtt: torch.Tensor
    W: torch.Tensor
    St: torch.Tensor
    Stt: torch.Tensor
    Sy: torch.Tensor
    Sty: torch.Tensor
    Syy: torch.Tensor
    n_raw: torch.Tensor
    mean_y: torch.Tensor

    _SUMS = ("V", "Vt", "Vtt", "W", "St", "Stt", "Sy", "Sty", "Syy", "n_raw")


def sum_moments(parts: list[CellMoments]) -> CellMoments:
    """The moments of the union of sample sets binned on the same cells (same centre, width
    and mean_y)."""
    first = parts[0]
    sums = {k: torch.stack([getattr(p, k) for p in parts]).sum(0) for k in CellMoments._SUMS}
    return CellMoments(centre=first.centre, width=first.width, mean_y=first.mean_y, **sums)


def cell_moments(
    t: torch.Tensor,
    Y: torch.Tensor,
    w: torch.Tensor,
    index: torch.Tensor,
    centre: torch.Tensor,
    width: float,
    mean_y: torch.Tensor,
    scatter: bool = True,
) -> CellMoments:
    """Sums of samples t (N,) s, Y (N, C) (0 where w is 0), w (N, C) or (N, 1), over the cells
    index (N,) (long, into centre (K,)); values centred by mean_y (C,). scatter: also Syy."""
    K = centre.shape[0]
    row_w = w.amax(1)
    dt = t - centre[index]
    dtc = dt[:, None]
    Yc = Y - mean_y
    unit = w.shape[1] == 1 and bool((w == 1).all())
    wY = Yc if unit else w * Yc  # (N, C) passes are the cost here: keep them few
    C = Y.shape[1]
    return CellMoments(
        centre=centre,
        width=float(width),
        V=_sums(index, K, row_w),
        Vt=_sums(index, K, row_w * dt),
        Vtt=_sums(index, K, row_w * dt * dt),
        W=_sums(index, K, w).expand(K, C),
        St=_sums(index, K, w * dtc).expand(K, C),
        Stt=_sums(index, K, w * dtc * dtc).expand(K, C),
        Sy=_sums(index, K, wY),
        Sty=_sums(index, K, wY * dtc),
        Syy=_sums(index, K, wY * Yc) if scatter else torch.zeros_like(Yc[:1]).expand(K, C),
        n_raw=(w > 0).sum(0).to(t.dtype).expand(C),
        mean_y=mean_y,
    )


def _two_point_cells(
    t: torch.Tensor,
    Y: torch.Tensor,
    w: torch.Tensor,
    row_w: torch.Tensor,
    cells: int,
    scatter: bool,
) -> Binned:
    """Cells of [min t, max t] reduced to two pseudo-samples each (`two_point_knots`)."""
    index, K, width = _cell_index(t, cells)
    mid = _sums(index, K, row_w * t) / _sums(index, K, row_w)  # cell mean times: dt stays small
    if scatter:
        # Centred values: the scatter sums below cancel less.
        mean_y = (Y if w.shape[1] == 1 and bool((w == 1).all()) else w * Y).sum(0)
        mean_y = mean_y / torch.clamp(w.sum(0), min=1e-300)
    else:
        mean_y = torch.zeros(Y.shape[1], dtype=Y.dtype, device=Y.device)
    moments = cell_moments(t, Y, w, index, mid, float(width), mean_y, scatter)
    return two_point_knots(moments, scatter)


def two_point_knots(m: CellMoments, scatter: bool = False) -> Binned:
    """Cells reduced to two pseudo-samples each that keep the cell's moments.

    A cell with summed weight W, weighted mean time m, time spread D (standard deviation,
    from the row weights) and, per channel, weighted mean value v and weighted slope b becomes
    the samples (m - D, v - b D) and (m + D, v + b D), weight W / 2 each. They reproduce the
    cell's sums of w, w t, w t^2, w y and w t y, so for any r that is quadratic within the cell
    the binned objective differs from the raw one only by a constant; for the spline (cubic
    within the cell) the fit's error is second order in the cell width (measured), where
    putting all samples at one time moves noisy samples in time (first order). Cells with one
    distinct time keep one sample; empty cells none. A channel with its own
    missing samples keeps its sums of w, w y and w t y about the shared times, but not its own
    mean time: a first-order error of slope times that shift, as with one knot per cell.
    scatter: rss_within from Syy (GCV needs it; 0 otherwise).
    """
    used = m.V > 0
    if not bool(used.all()):
        keep = {k: getattr(m, k)[used] for k in CellMoments._SUMS if k != "n_raw"}
        m = CellMoments(
            centre=m.centre[used], width=m.width, n_raw=m.n_raw, mean_y=m.mean_y, **keep
        )
    C, width = m.W.shape[1], m.width
    Vr = m.V
    shift = m.Vt / Vr
    mid = m.centre + shift
    spread_t = torch.sqrt(torch.clamp(m.Vtt / Vr - shift * shift, min=0.0))
    Wk = m.W
    Wc = torch.clamp(Wk, min=1e-300)
    ybar = m.Sy / Wc
    var_t = m.Stt - m.St * m.St / Wc
    cov = m.Sty - m.St * m.Sy / Wc  # sum w (t - t_c)(y - ybar), t_c the channel's own mean time
    has_slope = var_t > 1e-12 * torch.clamp(width * width * Wk, min=1e-300)
    slope = torch.where(has_slope, cov / torch.clamp(var_t, min=1e-300), 0.0)
    if scatter:
        line = m.Syy - Wk * ybar * ybar - torch.where(has_slope, cov * slope, 0.0)
        rss_within = torch.clamp(line, min=0.0).sum(0).expand(C).contiguous()
    else:
        rss_within = torch.zeros(C, dtype=Wk.dtype, device=Wk.device)
    two = spread_t > 1e-9 * width
    D = torch.where(two, spread_t, 1.0)[:, None]
    # Values v -+ q keep the channel's sum w t y: q = cov / (W D), which is b D where the
    # channel has the row weights, and never extrapolates a slope from a few own samples.
    q = torch.where(two[:, None] & (Wk > 0), cov / (Wc * D), 0.0)
    times = torch.cat([mid - torch.where(two, spread_t, 0.0), (mid + spread_t)[two]])
    values = torch.cat([ybar - q, (ybar + q)[two]])
    half = torch.where(two[:, None], Wk / 2.0, Wk)
    weights = torch.cat([half, half[two]])
    knots, where = torch.unique(times, sorted=True, return_inverse=True)
    M = knots.shape[0]
    Wm = _sums(where, M, weights)
    Ym = _sums(where, M, weights * values) / torch.clamp(Wm, min=1e-300)
    Ym = torch.where(Wm > 0, Ym + m.mean_y[None, :], 0.0)
    return Binned(
        knots=knots,
        W=Wm.expand(M, C).contiguous(),
        Y=Ym,
        n_raw=m.n_raw,
        rss_within=rss_within,
    )
