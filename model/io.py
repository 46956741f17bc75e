"""Model files: safetensors (raw little-endian tensors) plus a JSON header. No pickle.

Layout: tensors `knots` (M,) s, `tau` (M, C), `beta` (n, C), `rho` (C,), `gcv` (C,),
`n_samples` (C,) and, for general A, `a` (n,); the safetensors metadata entry `trajcheck` holds
JSON: format name, format version, order, origin, y_ndim and the SHA-256 of the tensors'
bytes (so that an edited file is refused, not silently used). The piecewise-cubic table is
recomputed on load from tau and beta, never read from the file.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from trajcheck.core.files import atomic_write
from trajcheck.model.errors import ModelFileError, ModelVersionError
from trajcheck.model.gramian import companion, integrator_gramian
from trajcheck.model.piecewise import cubic_coefficients
from trajcheck.model.validation import resolve_device

if TYPE_CHECKING:
    from trajcheck.model.spline import SmoothingSpline

FORMAT_NAME = "trajcheck.spline"
FORMAT_VERSION = 1
_TENSORS = ("knots", "tau", "beta", "rho", "gcv", "n_samples")


def content_digest(tensors: dict[str, torch.Tensor], header: dict) -> str:
    """Hex SHA-256 over the header fields (but `sha256` itself) and every tensor's bytes.

    The value stored in the header's `sha256` field; `load_spline` refuses a file whose
    contents give another.
    """
    h = hashlib.sha256()
    fields = {k: v for k, v in header.items() if k != "sha256"}
    h.update(json.dumps(fields, sort_keys=True).encode())
    for name in sorted(tensors):
        h.update(name.encode())
        h.update(tensors[name].contiguous().cpu().numpy().tobytes())
    return h.hexdigest()


def save_spline(spline: SmoothingSpline, path: str | Path) -> Path:
    """Write a fitted spline to `path` atomically (`trajcheck.core.files.atomic_write`).

    The folder must exist (ModelFileError otherwise); a reader sees the old file or the new
    one, never part of one. Returns the path.
    """
    path = Path(path)
    tensors = {
        "knots": spline.knots_,
        "tau": spline.tau_,
        "beta": spline.beta_,
        "rho": spline.rho_,
        "gcv": spline.gcv_,
        "n_samples": spline.n_samples_,
    }
    if spline.a_ is not None:
        tensors["a"] = spline.a_[-1]
    tensors = {k: v.detach().to("cpu", torch.float64).contiguous() for k, v in tensors.items()}
    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "order": int(spline.order),
        "origin": float(spline.origin_),
        "y_ndim": int(spline.y_ndim_),
        "rho_param": spline.rho if isinstance(spline.rho, str) else None,
        "knots_param": spline.knots,
    }
    header["sha256"] = content_digest(tensors, header)
    metadata = {"trajcheck": json.dumps(header)}
    try:
        if not path.parent.is_dir():
            raise FileNotFoundError(f"no folder {path.parent}")
        atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata=metadata))
    except (OSError, SafetensorError) as err:
        raise ModelFileError(f"cannot write model file {path}: {err}") from err
    return path


def _read(path: Path) -> tuple[dict[str, torch.Tensor], dict]:
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    try:
        tensors = load_file(str(path))
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as err:
        raise ModelFileError(
            f"{path} is not a readable model file (truncated or corrupt?): {err}"
        ) from err
    if "trajcheck" not in meta:
        raise ModelFileError(f"{path} has no 'trajcheck' header; it is not a trajcheck model")
    try:
        header = json.loads(meta["trajcheck"])
    except json.JSONDecodeError as err:
        raise ModelFileError(f"{path}: the 'trajcheck' header is not valid JSON: {err}") from err
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise ModelFileError(f"{path}: header format is not {FORMAT_NAME!r}")
    return tensors, header


def _check(path: Path, tensors: dict[str, torch.Tensor], header: dict) -> None:
    version = header.get("version")
    if version != FORMAT_VERSION:
        raise ModelVersionError(
            f"{path} has model format version {version!r}, but this trajcheck reads version "
            f"{FORMAT_VERSION}; re-fit the model or use the trajcheck that wrote it"
        )
    missing = [name for name in _TENSORS if name not in tensors]
    if missing:
        raise ModelFileError(f"{path} lacks tensors {missing}")
    for key, kind in (("order", int), ("origin", float), ("y_ndim", int), ("sha256", str)):
        if not isinstance(header.get(key), kind) or isinstance(header.get(key), bool):
            raise ModelFileError(f"{path}: header field {key!r} is missing or not {kind.__name__}")
    if header["sha256"] != content_digest(tensors, header):
        raise ModelFileError(f"{path}: checksum does not match the contents (file edited?)")
    n, M = header["order"], tensors["knots"].shape[0]
    C = tensors["tau"].shape[1] if tensors["tau"].ndim == 2 else -1
    shapes_ok = (
        n >= 1
        and header["y_ndim"] in (1, 2)
        and tensors["knots"].ndim == 1
        and n < M
        and tuple(tensors["tau"].shape) == (M, C)
        and tuple(tensors["beta"].shape) == (n, C)
        and all(tuple(tensors[k].shape) == (C,) for k in ("rho", "gcv", "n_samples"))
        and ("a" not in tensors or tuple(tensors["a"].shape) == (n,))
        and bool((tensors["knots"][1:] > tensors["knots"][:-1]).all())
    )
    if not shapes_ok:
        raise ModelFileError(f"{path}: tensor shapes do not agree with each other or the header")


def load_spline(path: str | Path, device: str | torch.device | None = None) -> SmoothingSpline:
    """Read a spline written by `save_spline` onto `device` (None = CUDA when available)."""
    from trajcheck.model.spline import SmoothingSpline

    path = Path(path)
    tensors, header = _read(path)
    _check(path, tensors, header)
    dev = resolve_device(device)
    tensors = {k: v.to(dev) for k, v in tensors.items()}
    n = header["order"]
    a = tensors.get("a")
    rho = header.get("rho_param") or tensors["rho"].cpu().numpy()
    spline = SmoothingSpline(
        order=n,
        rho=rho,
        a=None if a is None else a.cpu().numpy(),
        knots=header.get("knots_param"),
        device=dev,
    )
    spline.device_ = dev
    spline.a_ = None if a is None else companion(a)
    spline.origin_ = header["origin"]
    spline.knots_ = tensors["knots"]
    spline.tau_ = tensors["tau"]
    spline.beta_ = tensors["beta"]
    spline.rho_ = tensors["rho"]
    spline.gcv_ = tensors["gcv"]
    spline.n_samples_ = tensors["n_samples"]
    spline.n_channels_ = int(tensors["tau"].shape[1])
    spline.y_ndim_ = header["y_ndim"]
    spline.coef_ = None
    if spline.is_cubic_:
        s = spline.knots_ - spline.origin_
        spline.coef_ = cubic_coefficients(s, spline.tau_, spline.beta_, integrator_gramian(s, s, 2))
    return spline
