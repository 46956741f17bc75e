"""Bad input and bad use get clear errors naming what is wrong."""

from __future__ import annotations

import numpy as np
import pytest

from trajcheck.model import (
    ModelInputError,
    NotFittedError,
    RegistrationError,
    SmoothingSpline,
    fit_runs,
)

T = np.linspace(0.0, 1.0, 20)
Y = np.sin(T)


def _fit(**params):
    return SmoothingSpline(device="cpu", **params)


def test_bad_shapes() -> None:
    with pytest.raises(ModelInputError, match=r"t has shape \(20, 1\), but a 1-D"):
        _fit().fit(T[:, None], Y)
    with pytest.raises(ModelInputError, match=r"y has shape \(19,\), but \(N,\) or \(N, C\)"):
        _fit().fit(T, Y[:-1])
    with pytest.raises(ModelInputError, match=r"weights has shape \(20, 3\)"):
        _fit().fit(T, np.stack([Y, Y], 1), np.ones((20, 3)))


def test_non_finite_times_and_values() -> None:
    bad = T.copy()
    bad[3] = np.nan
    with pytest.raises(ModelInputError, match="t has 1 non-finite times"):
        _fit().fit(bad, Y)
    with pytest.raises(ModelInputError, match="y contains inf; use NaN"):
        _fit().fit(T, np.where(T > 0.5, np.inf, Y))
    with pytest.raises(ModelInputError, match="must be numeric"):
        _fit().fit(["a"] * 20, Y)


def test_negative_weights() -> None:
    w = np.ones(20)
    w[0] = -1.0
    with pytest.raises(ModelInputError, match="weights must be finite and >= 0"):
        _fit().fit(T, Y, w)


def test_bad_parameters() -> None:
    with pytest.raises(ModelInputError, match="order=0, but a positive integer"):
        _fit(order=0).fit(T, Y)
    with pytest.raises(ModelInputError, match="a has 1 values, but order=2"):
        _fit(a=[1.0]).fit(T, Y)
    with pytest.raises(ModelInputError, match=r"rho=-1.0|rho must be finite and > 0"):
        _fit(rho=-1.0).fit(T, Y)
    with pytest.raises(ModelInputError, match="rho='gcv', but a positive number"):
        _fit(rho="gcv").fit(T, Y)
    with pytest.raises(ModelInputError, match="rho has 3 values, but y has 1 channels"):
        _fit(rho=[1.0, 2.0, 3.0]).fit(T, Y)
    with pytest.raises(ModelInputError, match="knots=2, but None"):
        _fit(knots=2).fit(T, Y)
    with pytest.raises(ModelInputError, match="is not a torch device"):
        SmoothingSpline(device="quantum").fit(T, Y)


def test_too_few_samples_in_a_channel() -> None:
    Y2 = np.stack([Y, np.where(T < 0.1, Y, np.nan)], axis=1)  # channel 1: 2 samples
    with pytest.raises(ModelInputError, match="channel 1 has samples at 2 distinct times"):
        _fit().fit(T, Y2)


def test_unfitted_use() -> None:
    spl = _fit()
    with pytest.raises(NotFittedError, match="not fitted yet"):
        spl.predict(T)
    with pytest.raises(AttributeError):  # NotFittedError is also an AttributeError
        spl.save("x.safetensors")


def test_bad_derivative_and_query() -> None:
    spl = _fit().fit(T, Y)
    with pytest.raises(ModelInputError, match="derivative=4, but this spline"):
        spl.predict(T, derivative=4)  # order 2: 0..3
    with pytest.raises(ModelInputError, match=r"derivative=1\.5, but an integer"):
        spl.predict(T, derivative=1.5)
    with pytest.raises(ModelInputError, match="t_new has 1 non-finite"):
        spl.predict([np.nan])
    general = _fit(order=3).fit(T, Y)
    with pytest.raises(ModelInputError, match=r"supports 0..5"):
        general.predict(T, derivative=6)  # 2n-1 for the state form
    dense = _fit(order=3, method="dense").fit(T, Y)
    with pytest.raises(ModelInputError, match=r"supports 0..2"):
        dense.predict(T, derivative=3)  # n-1 for the kernel form of other orders


def test_bad_runs() -> None:
    with pytest.raises(ModelInputError, match="runs is empty"):
        fit_runs([])
    with pytest.raises(ModelInputError, match=r"runs\[1\] is not a \(t, Y\) pair"):
        fit_runs([(T, Y), T])
    with pytest.raises(ModelInputError, match=r"runs\[1\] has 2 channels, but runs\[0\] has 1"):
        fit_runs([(T, Y), (T, np.stack([Y, Y], 1))])
    with pytest.raises(RegistrationError, match=r"runs\[1\] has 3 samples"):
        fit_runs([(T, Y), (T[:3], Y[:3])], device="cpu")
