"""Model files: safetensors (raw little-endian tensors) plus a JSON header. No pickle.

Layout (format version 2): tensors `knots` (M,) s, `rho` (C,), `gcv` (C,), `gcv_at_edge` (C,)
(1.0 = True), `n_samples` (C,), for general A `a` (n,), and by the header's `representation`:
"state" (the state-space smoother, docs/method.md §2.9) `states` (M, n, C) and `costates`
(M, n, C); "kernel" (method="dense") `tau` (M, C) and `beta` (n, C). The safetensors metadata
entry `trajcheck` holds JSON: format name, format version, representation, order, origin,
y_ndim, the fit's parameters and the SHA-256 of the header and the tensors' bytes (so that an
edited file is refused, not silently used). The piecewise-cubic table is recomputed on load,
never read from the file.

Version 1 files (kernel form only, no `gcv_at_edge`, written before the state-space solver)
still load, as method="dense" fits; other versions are refused with a ModelVersionError.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from trajcheck.core.files import atomic_write
from trajcheck.model.errors import ModelFileError, ModelVersionError
from trajcheck.model.gramian import companion
from trajcheck.model.validation import resolve_device

if TYPE_CHECKING:
    from trajcheck.model.spline import SmoothingSpline

FORMAT_NAME = "trajcheck.spline"
FORMAT_VERSION = 2
#: Versions this trajcheck reads.
READABLE_VERSIONS = (1, 2)
_COMMON = ("knots", "rho", "gcv", "n_samples")
_FORMS = {"kernel": ("tau", "beta"), "state": ("states", "costates")}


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
    form = spline.representation_
    tensors = {name: getattr(spline, name + "_") for name in (*_COMMON, *_FORMS[form])}
    tensors["gcv_at_edge"] = spline.gcv_at_edge_
    if spline.a_ is not None:
        tensors["a"] = spline.a_[-1]
    tensors = {k: v.detach().to("cpu", torch.float64).contiguous() for k, v in tensors.items()}
    floor = spline.rho_floor
    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "representation": form,
        "order": int(spline.order),
        "origin": float(spline.origin_),
        "y_ndim": int(spline.y_ndim_),
        "rho_param": spline.rho if isinstance(spline.rho, str) else None,
        "knots_param": spline.knots,
        "method_param": spline.method,
        "rho_floor_param": None if floor is None else np.asarray(floor, float).tolist(),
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


def _form(path: Path, header: dict) -> str:
    """The file's representation: version 1 files are all kernel form."""
    version = header.get("version")
    if version not in READABLE_VERSIONS:
        raise ModelVersionError(
            f"{path} has model format version {version!r}, but this trajcheck reads versions "
            f"{', '.join(map(str, READABLE_VERSIONS))}; re-fit the model or use the trajcheck "
            "that wrote it"
        )
    form = header.get("representation", "kernel") if version >= 2 else "kernel"
    if form not in _FORMS:
        raise ModelFileError(f"{path}: header representation {form!r} is not one of {list(_FORMS)}")
    return form


def _check(path: Path, tensors: dict[str, torch.Tensor], header: dict) -> str:
    """Refuse what is not a consistent model file; returns its representation."""
    form = _form(path, header)
    needed = (*_COMMON, *_FORMS[form]) + (("gcv_at_edge",) if header["version"] >= 2 else ())
    missing = [name for name in needed if name not in tensors]
    if missing:
        raise ModelFileError(f"{path} lacks tensors {missing}")
    for key, kind in (("order", int), ("origin", float), ("y_ndim", int), ("sha256", str)):
        if not isinstance(header.get(key), kind) or isinstance(header.get(key), bool):
            raise ModelFileError(f"{path}: header field {key!r} is missing or not {kind.__name__}")
    if header["sha256"] != content_digest(tensors, header):
        raise ModelFileError(f"{path}: checksum does not match the contents (file edited?)")
    if not _shapes_ok(tensors, header, form):
        raise ModelFileError(f"{path}: tensor shapes do not agree with each other or the header")
    return form


def _shapes_ok(tensors: dict[str, torch.Tensor], header: dict, form: str) -> bool:
    n, knots = header["order"], tensors["knots"]
    M = knots.shape[0] if knots.ndim == 1 else -1
    C = tensors["rho"].shape[0] if tensors["rho"].ndim == 1 else -1
    if form == "kernel":
        body = tuple(tensors["tau"].shape) == (M, C) and tuple(tensors["beta"].shape) == (n, C)
    else:
        body = all(tuple(tensors[k].shape) == (M, n, C) for k in ("states", "costates"))
    per_channel = [k for k in ("gcv", "n_samples", "gcv_at_edge") if k in tensors]
    return (
        n >= 1
        and header["y_ndim"] in (1, 2)
        and n < M
        and body
        and all(tuple(tensors[k].shape) == (C,) for k in per_channel)
        and ("a" not in tensors or tuple(tensors["a"].shape) == (n,))
        and bool((knots[1:] > knots[:-1]).all())
    )


def load_spline(path: str | Path, device: str | torch.device | None = None) -> SmoothingSpline:
    """Read a spline written by `save_spline` onto `device` (None = CUDA when available)."""
    from trajcheck.model.spline import SmoothingSpline

    path = Path(path)
    tensors, header = _read(path)
    form = _check(path, tensors, header)
    dev = resolve_device(device)
    tensors = {k: v.to(dev) for k, v in tensors.items()}
    a = tensors.get("a")
    spline = SmoothingSpline(
        order=header["order"],
        rho=header.get("rho_param") or tensors["rho"].cpu().numpy(),
        a=None if a is None else a.cpu().numpy(),
        knots=header.get("knots_param"),
        method=header.get("method_param", "dense"),
        rho_floor=header.get("rho_floor_param"),
        device=dev,
    )
    spline.device_ = dev
    spline.a_ = None if a is None else companion(a)
    spline.origin_ = header["origin"]
    spline.knots_ = tensors["knots"]
    spline.rho_ = tensors["rho"]
    spline.gcv_ = tensors["gcv"]
    edge = tensors.get("gcv_at_edge")
    no_edge = torch.zeros_like(spline.rho_, dtype=torch.bool)
    spline.gcv_at_edge_ = no_edge if edge is None else edge > 0
    spline.n_samples_ = tensors["n_samples"]
    spline.n_channels_ = int(tensors["rho"].shape[0])
    spline.y_ndim_ = header["y_ndim"]
    if form == "state":
        spline.set_state_form(tensors["states"], tensors["costates"])
    else:
        spline.set_kernel_form(tensors["tau"], tensors["beta"], None)
    return spline
