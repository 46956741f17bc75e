"""The one place where trajcheck.model checks and converts its inputs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from trajcheck.model.errors import ModelInputError


def resolve_device(device: str | torch.device | None) -> torch.device:
    """`None` -> CUDA when available, else CPU; anything else as torch understands it."""
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ModelInputError(f"device={device!r} is not a torch device: {err}") from err


def as_tensor(x: Any, name: str, device: torch.device) -> torch.Tensor:
    """numpy array, torch tensor or sequence -> float64 tensor on `device`."""
    try:
        if isinstance(x, torch.Tensor):
            return x.detach().to(device=device, dtype=torch.float64)
        arr = np.asarray(x, dtype=np.float64)
        if not arr.flags.writeable:  # e.g. a view of a pyarrow buffer; torch wants to own it
            arr = arr.copy()
        return torch.as_tensor(arr, device=device)
    except (TypeError, ValueError) as err:
        raise ModelInputError(f"{name} must be numeric (array or tensor): {err}") from err


def check_times(t: torch.Tensor, name: str = "t") -> torch.Tensor:
    """t must be 1-D and finite: (N,) seconds."""
    if t.ndim != 1:
        raise ModelInputError(
            f"{name} has shape {tuple(t.shape)}, but a 1-D (N,) array is expected"
        )
    if not bool(torch.isfinite(t).all()):
        bad = int((~torch.isfinite(t)).sum())
        raise ModelInputError(
            f"{name} has {bad} non-finite times (NaN or inf); times must be finite"
        )
    return t


def check_samples(
    t: Any, y: Any, weights: Any, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, int]:
    """Validate one data set for a fit.

    t: (N,) s; y: (N,) or (N, C), NaN = missing; weights: None, (N,) or (N, C), >= 0.
    Returns t (N,), Y (N, C) with zeros where missing, w (N, C) with zeros where missing (or
    (N, 1) when all channels share the weights), and y's number of dimensions (so that
    predictions come back in the caller's shape).
    """
    t = check_times(as_tensor(t, "t", device))
    Y = as_tensor(y, "y", device)
    y_ndim, y_shape = Y.ndim, tuple(Y.shape)
    if Y.ndim == 1:
        Y = Y[:, None]
    if Y.ndim != 2 or Y.shape[0] != t.shape[0]:
        raise ModelInputError(
            f"y has shape {y_shape}, but (N,) or (N, C) with N = len(t) = {t.shape[0]} is expected"
        )
    # One reduction instead of an (N, C) mask in the common case: NaN and inf propagate into
    # the sum (a finite sum can only overflow to inf, which falls back to the full check).
    all_finite = bool(torch.isfinite(Y.sum()))
    finite = None if all_finite else torch.isfinite(Y)
    if not all_finite and bool(torch.isinf(Y).any()):
        raise ModelInputError("y contains inf; use NaN to mark a missing sample")
    if weights is None:
        w = torch.ones((Y.shape[0], 1), dtype=Y.dtype, device=device)
    else:
        w = as_tensor(weights, "weights", device)
        if w.ndim == 1:
            w = w[:, None]
        if w.ndim != 2 or w.shape[0] != t.shape[0] or w.shape[1] not in (1, Y.shape[1]):
            raise ModelInputError(
                f"weights has shape {tuple(w.shape)}, but (N,) or (N, C) matching y "
                f"{y_shape} is expected"
            )
        if not bool(torch.isfinite(w).all()) or bool((w < 0).any()):
            raise ModelInputError("weights must be finite and >= 0 (0 = ignore the sample)")
    if not all_finite:
        # NaN = missing for that channel only: weight 0 there (w becomes per channel).
        w = torch.where(finite, w, 0.0)
        Y = torch.where(finite, Y, 0.0)
    return t, Y, w, y_ndim


def check_order(order: Any, a: Any) -> tuple[int, np.ndarray | None]:
    """order is an int >= 1; a is None or n finite companion coefficients."""
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ModelInputError(f"order={order!r}, but a positive integer n is expected")
    if a is None:
        return int(order), None
    arr = np.asarray(a, dtype=np.float64).reshape(-1)
    if arr.shape[0] != order or not np.isfinite(arr).all():
        raise ModelInputError(
            f"a has {arr.shape[0]} values, but order={order} finite companion coefficients "
            "a_1..a_n are expected"
        )
    return int(order), arr


def check_rho(rho: Any, n_channels: int) -> np.ndarray | None:
    """rho: "auto" -> None; a positive float or one positive value per channel -> (C,)."""
    if isinstance(rho, str):
        if rho == "auto":
            return None
        raise ModelInputError(f'rho={rho!r}, but a positive number, one per channel or "auto"')
    arr = np.asarray(rho, dtype=np.float64).reshape(-1)
    if arr.shape[0] == 1:
        arr = np.repeat(arr, n_channels)
    if arr.shape[0] != n_channels:
        raise ModelInputError(f"rho has {arr.shape[0]} values, but y has {n_channels} channels")
    if not (np.isfinite(arr).all() and (arr > 0).all()):
        raise ModelInputError(f"rho must be finite and > 0, got {arr.tolist()}")
    return arr


def check_knots(knots: Any, order: int) -> int | str | None:
    """knots: None (exact), "auto", or an int number of cells > order."""
    if knots is None or (isinstance(knots, str) and knots == "auto"):
        return knots
    if isinstance(knots, bool) or not isinstance(knots, (int, np.integer)) or knots <= order:
        raise ModelInputError(
            f'knots={knots!r}, but None (exact), "auto" or an integer > order={order} is expected'
        )
    return int(knots)


def check_derivative(derivative: Any, order: int, top: int) -> int:
    """An integer 0..top (the highest derivative the fit defines)."""
    if isinstance(derivative, bool) or not isinstance(derivative, (int, np.integer)):
        raise ModelInputError(f"derivative={derivative!r}, but an integer 0..{top} is expected")
    if not 0 <= derivative <= top:
        raise ModelInputError(
            f"derivative={derivative}, but this spline (order {order}) supports 0..{top}"
        )
    return int(derivative)


METHODS = ("statespace", "dense")


def check_method(method: Any) -> str:
    """method: "statespace" (the O(M) Kalman smoother) or "dense" (the bordered system)."""
    if not isinstance(method, str) or method not in METHODS:
        raise ModelInputError(
            f"method={method!r}, but one of {', '.join(repr(m) for m in METHODS)} is expected"
        )
    return method


def check_rho_floor(floor: Any, n_channels: int, method: str) -> np.ndarray | None:
    """rho_floor: None, or a positive float / one positive value per channel -> (C,)."""
    if floor is None:
        return None
    if method != "statespace":
        raise ModelInputError(f'rho_floor needs method="statespace", not {method!r}')
    arr = np.asarray(floor, dtype=np.float64).reshape(-1)
    if arr.shape[0] == 1:
        arr = np.repeat(arr, n_channels)
    if arr.shape[0] != n_channels or not (np.isfinite(arr).all() and (arr > 0).all()):
        raise ModelInputError(
            f"rho_floor must be one finite value > 0 or one per channel ({n_channels}), "
            f"got {np.asarray(floor).tolist()}"
        )
    return arr


def check_runs(runs: Sequence[Any]) -> int:
    """runs: non-empty sequence of (t, Y) pairs with the same number of channels -> C."""
    if len(runs) == 0:
        raise ModelInputError("runs is empty; at least one (t, Y) run is needed")
    n_channels = None
    for r, run in enumerate(runs):
        if not isinstance(run, (tuple, list)) or len(run) != 2:
            raise ModelInputError(f"runs[{r}] is not a (t, Y) pair")
        Y = np.asarray(run[1])
        c = 1 if Y.ndim == 1 else Y.shape[1]
        if n_channels is None:
            n_channels = c
        elif c != n_channels:
            raise ModelInputError(
                f"runs[{r}] has {c} channels, but runs[0] has {n_channels}; every run needs the "
                "same channels in the same order"
            )
    return int(n_channels)
