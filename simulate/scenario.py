"""Scenario files: TOML that names a behaviour, its faults and the recording options.

    name = "knee_degraded"
    behavior = "walk"
    steps = 6
    [[faults]]
    kind = "joint_damping"
    joint = "l_leg_kny"
    value = 20.0
    onset_s = 0.0          # optional: the fault starts mid-run (s of plan time after the start)
    [recording]
    rate_hz = 200.0

Every field is checked before anything runs; an error names the file, the field and what was
expected. `load_scenario("normal")` reads `datasets/scenarios/normal.toml`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from trajcheck.core.datasets import datasets_dir
from trajcheck.core.robot import JOINT_NAMES, LINK_NAMES
from trajcheck.core.toml import check_keys, parse_toml, read_named_toml
from trajcheck.simulate.errors import ScenarioError
from trajcheck.simulate.gait import GaitParams

__all__ = [
    "FAULT_KINDS",
    "Fault",
    "RecordingOptions",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "scenario_dir",
]

#: kind -> (fields it needs, fields it may have). Every fault may have onset_s.
FAULT_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "link_mass_scale": (("link", "value"), ()),
    "joint_damping": (("joint", "value"), ()),
    "joint_friction": (("joint", "value"), ()),
    "encoder_bias": (("joint", "value"), ()),
    "encoder_noise": (("joint", "value"), ()),
    "effort_gain": (("joint", "value"), ()),
    "trip": ((), ("step", "height_m", "length_m", "width_m")),
    "push": (("value",), ("duration_s",)),
}
_NONNEGATIVE = {"joint_damping", "joint_friction", "encoder_noise", "effort_gain"}


@dataclass(frozen=True)
class Fault:
    """One fault. `value`'s unit depends on `kind` (scale, N m s/rad, N m, rad, factor, N)."""

    kind: str
    joint: str | None = None
    link: str | None = None
    value: float = 0.0
    onset_s: float = 0.0
    #: trip: which swing (1-based) meets the obstacle, and the box's size (m).
    step: int = 4
    height_m: float = 0.06
    length_m: float = 0.04
    width_m: float = 0.16
    #: push: how long the force acts (s).
    duration_s: float = 0.1

    def as_table(self) -> dict[str, Any]:
        """The fault as its scenario table: the fields that apply to its kind, plus onset_s."""
        need, may = FAULT_KINDS[self.kind]
        d = asdict(self)
        return {"kind": self.kind, **{k: d[k] for k in (*need, *may)}, "onset_s": self.onset_s}


@dataclass(frozen=True)
class RecordingOptions:
    """How the logger records a run (the scenario's [recording] table)."""

    #: Nominal sample rate (Hz) of /joint_states and /base/odom.
    rate_hz: float = 1000.0
    #: Probability that one sample is lost, and that a burst of losses starts at a sample.
    drop_prob: float = 0.002
    burst_prob: float = 0.0005
    #: Mean length of a burst of lost samples (samples, geometric).
    burst_mean: float = 25.0
    #: Standard deviation of header.stamp jitter around the true sample time (s).
    jitter_s: float = 5e-5
    #: Mean delay from header.stamp to the bag's log time (s) and its spread (s).
    log_delay_s: float = 0.002
    log_delay_jitter_s: float = 0.0005
    #: The logger starts up to this long after the simulation (s) and stops up to this early.
    start_offset_max_s: float = 0.3
    truncate_max_s: float = 0.6
    #: Sensor noise standard deviations: rad, rad/s, N m, m (base position).
    position_noise: float = 1e-4
    velocity_noise: float = 2e-3
    effort_noise: float = 0.3
    base_noise: float = 1e-4
    #: Shuffle the joint order of each JointState message, as some drivers do.
    permute_names: bool = True
    #: Stamp clock of sim t = 0 is epoch_ns plus a per-run offset of up to 1000 s.
    epoch_ns: int = 1_700_000_000_000_000_000

    def as_dict(self) -> dict[str, Any]:
        """The options as a JSON-ready dict."""
        return asdict(self)


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario."""

    name: str
    behavior: str = "walk"
    steps: int = 6
    faults: tuple[Fault, ...] = ()
    recording: RecordingOptions = field(default_factory=RecordingOptions)
    source: str | None = None
    #: Overrides of the walk's timing and geometry (the [gait] table; see GaitParams).
    gait: tuple[tuple[str, float], ...] = ()

    def gait_params(self) -> GaitParams:
        """The walk parameters: GaitParams' defaults, the scenario's steps and [gait] table."""
        return GaitParams(steps=self.steps, **dict(self.gait))


def scenario_dir() -> Path:
    """The shipped scenarios, `datasets/scenarios/`."""
    return datasets_dir("scenarios")


def _number(where: str, key: str, value: Any, *, integer: bool = False) -> float:
    ok = isinstance(value, int) if integer else isinstance(value, int | float)
    if isinstance(value, bool) or not ok or not math.isfinite(value):
        kind = "an integer" if integer else "a finite number"
        raise ScenarioError(f"{where}: field '{key}' must be {kind}, got {value!r}")
    return value


#: Fault fields that name a part of the robot: field -> (the robot's names, an example).
_TARGETS = {
    "joint": (JOINT_NAMES, "l_leg_kny", "JOINT_NAMES"),
    "link": (LINK_NAMES, "l_lleg", "LINK_NAMES"),
}


def _target(where: str, table: dict[str, Any], key: str) -> str:
    """The joint or link a fault names, checked against the robot."""
    names, example, listing = _TARGETS[key]
    if table[key] not in names:
        raise ScenarioError(
            f"{where}: field '{key}' is {table[key]!r}, not a {key} of the robot "
            f"(e.g. {example}; see trajcheck.simulate.{listing})"
        )
    return table[key]


def _positive(where: str, table: dict[str, Any], key: str) -> float:
    """Field `key` of `table` as a float that must be > 0."""
    value = float(_number(where, key, table[key]))
    if value <= 0:
        raise ScenarioError(f"{where}: field '{key}' must be > 0, got {value}")
    return value


def _fault_value(where: str, kind: str, value: Any) -> float:
    number = float(_number(where, "value", value))
    if kind == "link_mass_scale" and number <= 0:
        raise ScenarioError(f"{where}: field 'value' (mass scale) must be > 0, got {number}")
    if kind in _NONNEGATIVE and number < 0:
        raise ScenarioError(f"{where}: field 'value' must be >= 0 for '{kind}', got {number}")
    return number


def _fault_kind(where: str, table: Any) -> str:
    """The fault's kind, once the table, its keys and its required fields are checked."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: must be a table ([[faults]])")
    kind = table.get("kind")
    if kind not in FAULT_KINDS:
        known = ", ".join(sorted(FAULT_KINDS))
        raise ScenarioError(f"{where}: field 'kind' is {kind!r}; expected one of: {known}")
    need, may = FAULT_KINDS[kind]
    check_keys(table, {"kind", "onset_s", *need, *may}, f"{where} (kind '{kind}')", ScenarioError)
    for key in need:
        if key not in table:
            raise ScenarioError(f"{where}: kind '{kind}' needs field '{key}'")
    return kind


def _parse_fault(where: str, table: Any, steps: int) -> Fault:
    kind = _fault_kind(where, table)
    need, _ = FAULT_KINDS[kind]
    values: dict[str, Any] = {"kind": kind}
    for key in ("joint", "link"):
        if key in need:
            values[key] = _target(where, table, key)
    if "value" in need:
        values["value"] = _fault_value(where, kind, table["value"])
    onset = float(_number(where, "onset_s", table.get("onset_s", 0.0)))
    if onset < 0:
        raise ScenarioError(f"{where}: field 'onset_s' must be >= 0, got {onset}")
    values["onset_s"] = onset
    if kind == "trip":
        step = int(_number(where, "step", table.get("step", 4), integer=True))
        if not 1 <= step <= steps:
            raise ScenarioError(f"{where}: field 'step' must be in 1..{steps}, got {step}")
        values["step"] = step
    # The optional sizes and durations: > 0 where given (check_keys kept them to their kind).
    for key in ("height_m", "length_m", "width_m", "duration_s"):
        if key in table:
            values[key] = _positive(where, table, key)
    return Fault(**values)


def _parse_recording(where: str, table: Any) -> RecordingOptions:
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: [recording] must be a table")
    check_keys(
        table, (f.name for f in fields(RecordingOptions)), f"{where}: [recording]", ScenarioError
    )
    values: dict[str, Any] = {}
    for key, value in table.items():
        default = getattr(RecordingOptions(), key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ScenarioError(f"{where}: field 'recording.{key}' must be true or false")
            values[key] = value
            continue
        number = _number(where, f"recording.{key}", value, integer=isinstance(default, int))
        if number < 0:
            raise ScenarioError(f"{where}: field 'recording.{key}' must be >= 0, got {number}")
        values[key] = number if isinstance(default, int) else float(number)
    if "rate_hz" in values and not 1.0 <= values["rate_hz"] <= 1000.0:
        raise ScenarioError(
            f"{where}: field 'recording.rate_hz' must be in 1..1000 (the simulation runs at "
            f"1 kHz), got {values['rate_hz']}"
        )
    for key in ("drop_prob", "burst_prob"):
        if values.get(key, 0.0) >= 1.0:
            raise ScenarioError(f"{where}: field 'recording.{key}' must be < 1")
    return RecordingOptions(**values)


#: [gait] keys a scenario may set (s, m); the rest of GaitParams is fixed.
GAIT_KEYS = (
    "step_length",
    "single_s",
    "double_s",
    "swing_height",
    "stand_start_s",
    "stand_end_s",
)


def _parse_gait(where: str, table: Any) -> tuple[tuple[str, float], ...]:
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: [gait] must be a table")
    check_keys(table, GAIT_KEYS, f"{where}: [gait]", ScenarioError)
    out = []
    for key, value in table.items():
        number = float(_number(where, f"gait.{key}", value))
        low = 0.0 if key in ("step_length", "swing_height") else 0.1
        if not low <= number <= 5.0:
            raise ScenarioError(f"{where}: field 'gait.{key}' must be in {low}..5, got {number}")
        out.append((key, number))
    return tuple(sorted(out))


#: Top-level keys of a scenario file.
SCENARIO_KEYS = ("name", "behavior", "steps", "faults", "recording", "gait", "description")


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML `text`; `source` names it in errors."""
    data = parse_toml(text, source, ScenarioError)
    check_keys(data, SCENARIO_KEYS, source, ScenarioError)
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{source}: field 'name' must be a non-empty string")
    behavior = data.get("behavior", "walk")
    if behavior != "walk":
        raise ScenarioError(f"{source}: field 'behavior' is {behavior!r}; expected 'walk'")
    steps = int(_number(source, "steps", data.get("steps", 6), integer=True))
    if not 1 <= steps <= 50:
        raise ScenarioError(f"{source}: field 'steps' must be in 1..50, got {steps}")
    raw_faults = data.get("faults", [])
    if not isinstance(raw_faults, list):
        raise ScenarioError(f"{source}: field 'faults' must be an array of tables ([[faults]])")
    faults = tuple(
        _parse_fault(f"{source}: faults[{i}]", table, steps) for i, table in enumerate(raw_faults)
    )
    if sum(f.kind == "trip" for f in faults) > 1:
        raise ScenarioError(f"{source}: field 'faults': at most one 'trip' per scenario")
    recording = _parse_recording(source, data.get("recording", {}))
    gait = _parse_gait(source, data.get("gait", {}))
    return Scenario(name, behavior, steps, faults, recording, source, gait)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read a scenario: a path to a .toml file, or the name of one in `scenario_dir()`."""
    path, text = read_named_toml(name_or_path, scenario_dir(), "scenario", ScenarioError)
    return parse_scenario(text, str(path))
