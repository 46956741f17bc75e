"""Model files: round trip, and clear errors for truncated, edited or foreign files."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from trajcheck.model import ModelFileError, ModelVersionError, SmoothingSpline
from trajcheck.model.io import content_digest
from trajcheck.model.synthetic import irregular_times, wiggle


@pytest.fixture
def fitted(rng: np.random.Generator) -> SmoothingSpline:
    t = irregular_times(rng, 300)
    Y = np.stack([wiggle(t), 10 * np.cos(t)], axis=1) + 0.05 * rng.standard_normal((300, 2))
    return SmoothingSpline(rho="auto", knots=120, device="cpu").fit(t, Y)


def test_round_trip_predicts_identically(fitted: SmoothingSpline, tmp_path: Path) -> None:
    path = fitted.save(tmp_path / "model.safetensors")
    loaded = SmoothingSpline.load(path, device="cpu")
    grid = np.linspace(-4.0, 9.0, 500)
    for k in range(3):
        torch.testing.assert_close(loaded.predict(grid, k), fitted.predict(grid, k), rtol=0, atol=0)
    torch.testing.assert_close(loaded.rho_, fitted.rho_)
    assert loaded.rho == "auto"
    assert loaded.knots == 120


def test_round_trip_general_a_and_1d(rng: np.random.Generator, tmp_path: Path) -> None:
    t = np.sort(rng.uniform(0.0, 3.0, 40))
    spl = SmoothingSpline(rho=1e-3, a=[-1.0, 0.5], device="cpu").fit(t, np.sin(t))
    loaded = SmoothingSpline.load(spl.save(tmp_path / "a.safetensors"), device="cpu")
    assert loaded.predict(t).shape == (40,)
    torch.testing.assert_close(loaded.predict(t, 1), spl.predict(t, 1))


def test_truncated_file_is_refused(fitted: SmoothingSpline, tmp_path: Path) -> None:
    path = fitted.save(tmp_path / "model.safetensors")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="truncated or corrupt"):
        SmoothingSpline.load(path)


def test_edited_header_is_refused(fitted: SmoothingSpline, tmp_path: Path) -> None:
    path = fitted.save(tmp_path / "model.safetensors")
    data = path.read_bytes()
    old = b'\\"order\\": 2'
    assert old in data
    path.write_bytes(data.replace(old, b'\\"order\\": 3'))
    with pytest.raises(ModelFileError, match="checksum does not match"):
        SmoothingSpline.load(path)


def test_edited_tensor_bytes_are_refused(fitted: SmoothingSpline, tmp_path: Path) -> None:
    path = fitted.save(tmp_path / "model.safetensors")
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="checksum does not match"):
        SmoothingSpline.load(path)


def _rewrite_header(path: Path, **changes: object) -> None:
    from safetensors import safe_open
    from safetensors.torch import load_file

    tensors = load_file(str(path))
    with safe_open(str(path), framework="pt") as f:
        header = json.loads(f.metadata()["trajcheck"])
    header.update(changes)
    save_file(tensors, str(path), metadata={"trajcheck": json.dumps(header)})


def test_wrong_version_is_refused(fitted: SmoothingSpline, tmp_path: Path) -> None:
    path = fitted.save(tmp_path / "model.safetensors")
    _rewrite_header(path, version=99)
    with pytest.raises(
        ModelVersionError, match="format version 99, but this trajcheck reads versions 1, 2"
    ):
        SmoothingSpline.load(path)


def test_foreign_safetensors_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.safetensors"
    save_file({"x": torch.zeros(3)}, str(path))
    with pytest.raises(ModelFileError, match="no 'trajcheck' header"):
        SmoothingSpline.load(path)
    save_file({"x": torch.zeros(3)}, str(path), metadata={"trajcheck": "{not json"})
    with pytest.raises(ModelFileError, match="not valid JSON"):
        SmoothingSpline.load(path)
    save_file({"x": torch.zeros(3)}, str(path), metadata={"trajcheck": '{"format": "x"}'})
    with pytest.raises(ModelFileError, match="header format is not"):
        SmoothingSpline.load(path)


def _resave(path: Path, tensors: dict, header: dict) -> None:
    """Write a file whose checksum is valid for the given (inconsistent) contents."""
    header = {k: v for k, v in header.items() if k != "sha256"}
    header["sha256"] = content_digest(tensors, header)
    save_file(tensors, str(path), metadata={"trajcheck": json.dumps(header)})


def _contents(path: Path) -> tuple[dict, dict]:
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(str(path), framework="pt") as f:
        header = json.loads(f.metadata()["trajcheck"])
    return load_file(str(path)), header


def test_inconsistent_contents_are_refused(fitted: SmoothingSpline, tmp_path: Path) -> None:
    path = fitted.save(tmp_path / "model.safetensors")
    tensors, header = _contents(path)
    _resave(path, {k: v for k, v in tensors.items() if k != "costates"}, header)
    with pytest.raises(ModelFileError, match=r"lacks tensors \['costates'\]"):
        SmoothingSpline.load(path)
    _resave(path, {**tensors, "states": tensors["states"][:, :1].contiguous()}, header)
    with pytest.raises(ModelFileError, match="tensor shapes do not agree"):
        SmoothingSpline.load(path)
    _resave(path, tensors, {**header, "origin": "zero"})
    with pytest.raises(ModelFileError, match="header field 'origin' is missing or not float"):
        SmoothingSpline.load(path)


def test_pickle_is_never_loaded(tmp_path: Path) -> None:
    path = tmp_path / "evil.safetensors"
    path.write_bytes(pickle.dumps({"tau": [1, 2, 3]}))
    with pytest.raises(ModelFileError, match="not a readable model file"):
        SmoothingSpline.load(path)


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="does not exist"):
        SmoothingSpline.load(tmp_path / "nope.safetensors")


def test_unwritable_path_is_named(fitted: SmoothingSpline, tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="cannot write model file"):
        fitted.save(tmp_path / "no" / "such" / "dir" / "m.safetensors")


def test_a_failed_save_keeps_the_old_file(
    fitted: SmoothingSpline, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Saves are atomic: a write that dies half-way leaves the previous model and no debris."""
    import trajcheck.model.io as io

    path = fitted.save(tmp_path / "model.safetensors")
    before = path.read_bytes()

    def dies(tensors: dict, filename: str, metadata: dict) -> None:
        Path(filename).write_bytes(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(io, "save_file", dies)
    with pytest.raises(ModelFileError, match=r"cannot write model file.*disk full"):
        fitted.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.safetensors"]


def test_saved_file_has_the_usual_mode(fitted: SmoothingSpline, tmp_path: Path) -> None:
    import os

    old = os.umask(0o022)
    try:
        path = fitted.save(tmp_path / "model.safetensors")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


def _write_version_1(spline: SmoothingSpline, path: Path) -> None:
    """A file exactly as trajcheck wrote them before format version 2 (kernel form only)."""
    names = ("knots", "tau", "beta", "rho", "gcv", "n_samples")
    tensors = {k: getattr(spline, k + "_").to(torch.float64).contiguous() for k in names}
    header = {
        "format": "trajcheck.spline",
        "version": 1,
        "order": 2,
        "origin": float(spline.origin_),
        "y_ndim": int(spline.y_ndim_),
        "rho_param": "auto",
        "knots_param": spline.knots,
    }
    _resave(path, tensors, header)


def test_version_1_files_still_load(rng: np.random.Generator, tmp_path: Path) -> None:
    t = irregular_times(rng, 200)
    Y = np.stack([wiggle(t), 10 * np.cos(t)], axis=1) + 0.05 * rng.standard_normal((200, 2))
    old = SmoothingSpline(rho="auto", knots=80, method="dense", device="cpu").fit(t, Y)
    path = tmp_path / "v1.safetensors"
    _write_version_1(old, path)
    loaded = SmoothingSpline.load(path, device="cpu")
    assert loaded.representation_ == "kernel"
    assert loaded.method == "dense"
    assert not loaded.gcv_at_edge_.any()
    grid = np.linspace(t.min() - 1, t.max() + 1, 400)
    for k in range(4):
        torch.testing.assert_close(loaded.predict(grid, k), old.predict(grid, k), rtol=0, atol=0)
    # Written again, it is a version 2 file of the same fit.
    again = SmoothingSpline.load(loaded.save(tmp_path / "v2.safetensors"), device="cpu")
    torch.testing.assert_close(again.predict(grid), old.predict(grid), rtol=0, atol=0)


def test_state_form_round_trip_keeps_every_derivative(
    rng: np.random.Generator, tmp_path: Path
) -> None:
    t = irregular_times(rng, 300)
    y = wiggle(t) + 0.05 * rng.standard_normal(300)
    spl = SmoothingSpline(order=3, rho="auto", rho_floor=1e-9, device="cpu").fit(t, y)
    loaded = SmoothingSpline.load(spl.save(tmp_path / "s.safetensors"), device="cpu")
    assert loaded.representation_ == "state"
    assert loaded.rho_floor == 1e-9
    grid = np.linspace(t.min() - 1, t.max() + 1, 300)
    for k in range(6):
        torch.testing.assert_close(loaded.predict(grid, k), spl.predict(grid, k), rtol=0, atol=0)
    torch.testing.assert_close(loaded.gcv_at_edge_, spl.gcv_at_edge_)
