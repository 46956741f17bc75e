"""Detector model files: safetensors tensors plus a JSON header, never pickle.

The header (safetensors metadata key `trajcheck.detector`) records the format version, what the
model was fitted on (robot, behaviour, lake schema version, run ids, channels, source) and the
options, and the run threshold rule (`calibration`: conformal or parametric, the nominal and
the guaranteed or assumed false-alarm rate, the training runs it needs); the tensors hold the
curve, the residual distribution (with its degrees of freedom and the leave-one-out tail
table) and the calibration. The bytes
are deterministic (sorted keys, no timestamps), so their SHA-256 identifies the model: SCORES
records it to skip runs already scored by the same model.

Integrity: the header's `sha256` field is `model.io.content_digest` over the other header fields,
each tensor's name and bytes, and each tensor's dtype and shape. `load` recomputes it and refuses
a file whose contents give another (a flipped bit in a tensor, an edited header field or
threshold), before the caller writes anything. Files of earlier versions (1: no digest; 2: the
Hotelling sample score and the 1.5x margin rule; 3: the conformal rule's mean / sd
standardisation) are refused with a message to refit.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as st_save

from trajcheck.core.files import write_bytes_atomic
from trajcheck.eval.detect.calibration import RunCalibration
from trajcheck.eval.detect.curve import GridCurve
from trajcheck.eval.detect.local_stats import TAIL_KNOTS, LocalStats
from trajcheck.eval.errors import DetectorFileError
from trajcheck.model.io import content_digest

if TYPE_CHECKING:
    from trajcheck.eval.detect.estimator import Detector

__all__ = ["FORMAT", "FORMAT_VERSION", "load", "save", "to_bytes"]

FORMAT = "trajcheck.detector"
FORMAT_VERSION = 5
_KEY = "trajcheck.detector"


def _header(det: Detector) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "robot": det.robot_,
        "behavior": det.behavior_,
        "lake_schema_version": det.lake_schema_version_,
        "channels": det.channels_,
        "groups": det.groups_,
        "run_ids": det.run_ids_,
        "fitted_on": det.fitted_on_,
        "params": det.get_params(),
        "support": list(det.support_),
        "threshold": det.threshold_,
        "thresholds": [float(x) for x in det.thresholds_],
        "n_runs": det.n_runs_,
        "min_runs": det.min_runs_,
        "curve": {"s0": det.curve_.s0, "h": det.curve_.h},
        "stats": {"s0": det.stats_.s0, "h": det.stats_.h, "n_total": det.stats_.n_total},
        "calibration": det.calibration_.as_dict(),
    }


def _tensors(det: Detector) -> dict[str, torch.Tensor]:
    st = det.stats_
    out = {
        "curve.value": det.curve_.value,
        "curve.slope": det.curve_.slope,
        "stats.mean": st.mean,
        "stats.cov": st.cov,
        "stats.precision": st.precision,
        "stats.n_runs": st.n_runs,
        "stats.dof": st.dof,
        "stats.dof_channel": st.dof_channel,
        "stats.shrinkage": st.shrinkage,
        "stats.tail": st.tail,
        "groups.columns": det.columns_,
        "groups.mask": det.mask_.to(torch.uint8),
        "groups.c": det.c_,
        "channels.mean": det.mean_,
        "channels.scale": det.scale_,
        "floor": det.floor_,
        "quantile": det.quantile_,
        "loo_statistics": torch.as_tensor(det.loo_statistics_),
        "offsets": torch.as_tensor(det.offsets_),
        "scales": torch.as_tensor(det.scales_),
    }
    if getattr(det, "rho_", None) is not None:
        out["rho"] = det.rho_
    return {k: v.detach().cpu().contiguous() for k, v in out.items()}


def digest(tensors: dict[str, torch.Tensor], head: dict[str, Any]) -> str:
    """Hex SHA-256 of a detector file's contents: the value of its header's `sha256` field.

    `model.io.content_digest` over the header fields (but `sha256`) plus each tensor's dtype and
    shape, and each tensor's name and bytes; `head` is the header as JSON reads it back.
    """
    layout = {k: [str(v.dtype), list(v.shape)] for k, v in tensors.items()}
    return content_digest(tensors, {**head, "tensor_layout": layout})


def to_bytes(det: Detector) -> bytes:
    """The model file's bytes (deterministic for a given fitted detector)."""
    tensors = _tensors(det)
    head = json.loads(json.dumps(_header(det), allow_nan=True))  # the header as load sees it
    head["sha256"] = digest(tensors, head)
    meta = {_KEY: json.dumps(head, sort_keys=True, allow_nan=True)}
    return st_save(tensors, metadata=meta)


def save(det: Detector, path: Path) -> Path:
    """Write `det` to `path` atomically (`core.files.write_bytes_atomic`); returns `path`."""
    return write_bytes_atomic(path, to_bytes(det))


def _read(path: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The header (parsed JSON) and the tensors (CPU) of the detector file at `path`."""
    if not path.is_file():
        raise DetectorFileError(f"{path}: no such model file")
    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata() or {}
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118 (not a dict)
    except (SafetensorError, OSError, ValueError) as err:
        raise DetectorFileError(f"{path}: not a safetensors file ({err})") from err
    if _KEY not in meta:
        raise DetectorFileError(f"{path}: safetensors file without a {_KEY!r} header")
    try:
        head = json.loads(meta[_KEY])
    except json.JSONDecodeError as err:
        raise DetectorFileError(f"{path}: unreadable {_KEY!r} header ({err})") from err
    if not isinstance(head, dict):
        raise DetectorFileError(f"{path}: the {_KEY!r} header is not a JSON object")
    return head, tensors


def _check(path: Path, head: dict[str, Any], tensors: dict[str, torch.Tensor]) -> None:
    """Refuse another format, another format version, or contents that fail the digest."""
    if head.get("format") != FORMAT:
        raise DetectorFileError(f"{path}: format {head.get('format')!r}, expected {FORMAT!r}")
    if head.get("format_version") != FORMAT_VERSION:
        raise DetectorFileError(
            f"{path}: detector format version {head.get('format_version')!r}, this trajcheck "
            f"reads version {FORMAT_VERSION}; refit the model with `trajcheck fit`"
        )
    if not isinstance(head.get("sha256"), str):
        raise DetectorFileError(f"{path}: header has no 'sha256' checksum; refit the model")
    if head["sha256"] != digest(tensors, head):
        raise DetectorFileError(
            f"{path}: checksum does not match the contents (file edited or corrupt); "
            "refit the model or restore the file"
        )


def _build(
    path: Path,
    head: dict[str, Any],
    tensors: dict[str, torch.Tensor],
    device: str | torch.device | None,
) -> Detector:
    """A Detector holding the checked header's fields and tensors (not yet rebuilt)."""
    from trajcheck.eval.detect.estimator import Detector

    try:
        det = Detector(**head["params"], device=device)
        det.channels_ = list(head["channels"])
        det.groups_ = list(head["groups"])
        det.run_ids_ = list(head["run_ids"])
        det.robot_ = head["robot"]
        det.behavior_ = head["behavior"]
        det.lake_schema_version_ = head["lake_schema_version"]
        det.fitted_on_ = head["fitted_on"]
        det.support_ = (float(head["support"][0]), float(head["support"][1]))
        det.threshold_ = float(head["threshold"])
        det.thresholds_ = np.asarray(head["thresholds"], dtype=np.float64)
        det.n_runs_ = int(head["n_runs"])
        det.min_runs_ = int(head["min_runs"])
        det.curve_ = GridCurve(
            float(head["curve"]["s0"]),
            float(head["curve"]["h"]),
            tensors["curve.value"],
            tensors["curve.slope"],
        )
        det.stats_ = LocalStats(
            float(head["stats"]["s0"]),
            float(head["stats"]["h"]),
            tensors["stats.mean"],
            tensors["stats.cov"],
            tensors["stats.precision"],
            tensors["stats.n_runs"],
            int(head["stats"]["n_total"]),
            tensors["stats.dof"],
            tensors["stats.dof_channel"],
            tensors["stats.shrinkage"],
            tensors["stats.tail"],
        )
        det.calibration_ = RunCalibration.from_dict(head["calibration"])
        det.columns_ = tensors["groups.columns"]
        det.mask_ = tensors["groups.mask"].to(torch.bool)
        det.c_ = tensors["groups.c"]
        det.mean_ = tensors["channels.mean"]
        det.scale_ = tensors["channels.scale"]
        det.floor_ = tensors["floor"]
        det.quantile_ = tensors["quantile"]
        det.loo_statistics_ = tensors["loo_statistics"].numpy().astype(np.float64)
        det.offsets_ = tensors["offsets"].numpy().astype(np.float64)
        det.scales_ = tensors["scales"].numpy().astype(np.float64)
        det.rho_ = tensors.get("rho")
    except (KeyError, TypeError, IndexError) as err:
        raise DetectorFileError(f"{path}: incomplete detector file (missing {err})") from err
    return det


def load(path: Path, *, device: str | torch.device | None = None) -> Detector:
    """Read a detector file; raises DetectorFileError naming the file and the problem.

    The checks (format, version, the `sha256` digest, shapes) all run here, so a caller that
    loads the model before writing anything writes nothing for a damaged file.
    """
    head, tensors = _read(path)
    _check(path, head, tensors)
    det = _build(path, head, tensors, device)
    if len(det.channels_) != det.mean_.shape[0] or det.curve_.value.shape[1] != len(det.channels_):
        raise DetectorFileError(
            f"{path}: header lists {len(det.channels_)} channels but the tensors hold "
            f"{det.curve_.value.shape[1]}"
        )
    if tuple(det.stats_.tail.shape) != (len(det.groups_), TAIL_KNOTS.size):
        raise DetectorFileError(
            f"{path}: tail table of shape {tuple(det.stats_.tail.shape)}, expected "
            f"({len(det.groups_)}, {TAIL_KNOTS.size}) (groups, tail knots)"
        )
    det.rebuild()
    return det
