"""CPU and CUDA give the same fit (float64 on both)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trajcheck.model import SmoothingSpline, fit_runs
from trajcheck.model.synthetic import irregular_times, make_runs, wiggle

DEVICES = [
    "cpu",
    pytest.param(
        "cuda",
        marks=[
            pytest.mark.cuda,
            pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device here"),
        ],
    ),
]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize(("rho", "knots"), [(1e-3, None), ("auto", 200)])
def test_same_fit_on_every_device(device: str, rho, knots, rng: np.random.Generator) -> None:
    t = irregular_times(rng, 600)
    Y = np.stack([wiggle(t), 30 * np.sin(t)], axis=1) + 0.05 * rng.standard_normal((600, 2))
    Y[rng.random(600) < 0.1, 1] = np.nan
    cpu = SmoothingSpline(rho=rho, knots=knots, device="cpu").fit(t, Y)
    dev = SmoothingSpline(rho=rho, knots=knots, device=device).fit(t, Y)
    grid = np.linspace(t.min() - 1, t.max() + 1, 2000)
    for k in range(3):
        out = dev.predict(grid, k)
        assert out.device.type == device
        assert out.dtype == torch.float64
        np.testing.assert_allclose(out.cpu().numpy(), cpu.predict(grid, k).numpy(), atol=1e-9)
    np.testing.assert_allclose(dev.rho_.cpu().numpy(), cpu.rho_.numpy(), rtol=1e-9)


@pytest.mark.parametrize("device", DEVICES)
def test_same_registration_on_every_device(device: str) -> None:
    data = make_runs(3, n_channels=3, rates_hz=(200.0, 300.0), seed=9)
    cpu = fit_runs(data.runs, knots=300, device="cpu")
    dev = fit_runs(data.runs, knots=300, device=device)
    np.testing.assert_allclose(dev.offsets_, cpu.offsets_, atol=1e-9)


def test_default_device_is_cuda_when_available() -> None:
    spl = SmoothingSpline(rho=1e-2).fit(np.arange(10.0), np.arange(10.0) ** 2)
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert spl.predict([1.0]).device.type == expected


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("order", [2, 3])
def test_state_space_path_same_to_1e10(device: str, order: int, rng: np.random.Generator) -> None:
    # The exact O(N) path (knots=None, method="statespace") with GCV per channel: the same
    # rho, and the same curve and derivatives 0..2n-1 to 1e-10 of each channel's scale.
    t = irregular_times(rng, 2000)
    Y = np.stack([wiggle(t), 30 * np.sin(t)], axis=1) + 0.05 * rng.standard_normal((2000, 2))
    Y[rng.random(2000) < 0.1, 1] = np.nan
    cpu = SmoothingSpline(order=order, rho="auto", device="cpu").fit(t, Y)
    dev = SmoothingSpline(order=order, rho="auto", device=device).fit(t, Y)
    assert dev.states_.device.type == device
    np.testing.assert_allclose(dev.rho_.cpu().numpy(), cpu.rho_.numpy(), rtol=1e-10)
    grid = np.linspace(t.min() - 1, t.max() + 1, 3000)
    for k in range(2 * order):
        ref = cpu.predict(grid, k).numpy()
        out = dev.predict(grid, k)
        assert out.device.type == device
        scale = np.abs(ref).max(0)
        assert (np.abs(out.cpu().numpy() - ref).max(0) / scale).max() <= 1e-10, k


@pytest.mark.parametrize("device", DEVICES)
def test_leave_one_out_refit_same_to_1e10(device: str) -> None:
    # The detector's leave-one-run-out curves (exact refits on the full fit's registration and
    # rho): the same registration, rho and curve on every device.
    data = make_runs(4, n_channels=2, rates_hz=(200.0, 300.0), seed=12)
    cpu = fit_runs(data.runs, knots=None, device="cpu")
    dev = fit_runs(data.runs, knots=None, device=device)
    np.testing.assert_allclose(dev.offsets_, cpu.offsets_, atol=1e-10)
    np.testing.assert_allclose(dev.spline.rho_.cpu().numpy(), cpu.spline.rho_.numpy(), rtol=1e-10)
    grid = np.linspace(1.0, 9.0, 500)
    for r in (0, 2):
        a, b = dev.refit_without(data.runs, r), cpu.refit_without(data.runs, r)
        for k in (0, 1):
            out, ref = a.predict(grid, k).cpu().numpy(), b.predict(grid, k).numpy()
            np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
