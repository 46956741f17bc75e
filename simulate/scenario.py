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

Every field is checked before anything runs; an error names the file, the table, the field and
what was expected. The name becomes part of file names, so it must be a plain file name
(`check_file_name`); every number must lie in its physical range (`RANGES`, one table: fault
values, fault fields, [recording], [gait], steps), e.g.
"my.toml: faults[0]: value 1e+300 out of range [0.3, 20] for link_mass_scale (scale)".
`load_scenario("normal")` reads `datasets/scenarios/normal.toml`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple

from trajcheck.core.datasets import datasets_dir
from trajcheck.core.robot import JOINT_NAMES, LINK_NAMES
from trajcheck.core.toml import check_keys, parse_toml, read_named_toml
from trajcheck.simulate.errors import ScenarioError
from trajcheck.simulate.gait import GaitParams

__all__ = [
    "DAMPING_STEP_RATIO",
    "FAULT_KINDS",
    "JOINT_INERTIA",
    "MAX_NAME_BYTES",
    "RANGES",
    "Fault",
    "Range",
    "RecordingOptions",
    "Scenario",
    "check_file_name",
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
    "push": (("value",), ("duration_s", "direction_deg")),
}


class Range(NamedTuple):
    """The closed interval [low, high] a scenario number must lie in, its unit and why."""

    low: float
    high: float
    unit: str
    why: str


#: The physical range of every number a scenario holds, by table: "value" (a fault's `value`,
#: by fault kind), "faults" (the other fault fields), "recording", "gait" and "scenario" (the
#: top level). Some bounds depend on the scenario itself: a fault's onset_s is at most the walk's
#: length (GaitParams.duration_s) and a trip's step at most `steps`; start_offset_max_s plus
#: truncate_max_s must stay below the walk's length, and jitter_s at most a tenth of the sample
#: interval (0.1 / rate_hz: two stamps swap only at 7 sigma, so the clock never collapses them).
#: The robot: 90.7 kg, legs 0.80 m long (thigh 0.377 m + shin 0.422 m), pelvis 0.88 m high,
#: joint effort limits 5-400 N m.
RANGES: dict[str, dict[str, Range]] = {
    "value": {
        "link_mass_scale": Range(0.3, 20.0, "scale", "a foot at 0.1 diverges (0.2: 78 rad/s)"),
        "joint_damping": Range(0.0, 200.0, "N m s/rad", "and DAMPING_STEP_RATIO: no divergence"),
        "joint_friction": Range(0.0, 400.0, "N m", "the largest effort limit: a locked joint"),
        "encoder_bias": Range(-math.pi, math.pi, "rad", "half a turn either way"),
        "encoder_noise": Range(0.0, 1.0, "rad", "std; beyond, the reading holds no angle"),
        "effort_gain": Range(0.0, 100.0, "factor", "0 a dead sensor, 100 a N m / N cm mix-up"),
        "push": Range(-2000.0, 2000.0, "N", "about 2.2 g on the 90.7 kg robot"),
    },
    "faults": {
        "onset_s": Range(0.0, math.inf, "s", "0 to the walk's length"),
        "duration_s": Range(0.001, 5.0, "s", "one physics step (1 ms) to 5 s"),
        "direction_deg": Range(-180.0, 180.0, "degrees", "from +x (forward) toward +y (left)"),
        "step": Range(1, 50, "swing", "a swing of the walk: 1 to steps"),
        "height_m": Range(0.005, 0.3, "m", "5 mm to 0.3 m: a 0.4 m box touches the robot at once"),
        "length_m": Range(0.005, 1.0, "m", "5 mm to a stride and more"),
        "width_m": Range(0.005, 2.0, "m", "5 mm to far wider than both feet"),
    },
    "recording": {
        "rate_hz": Range(1.0, 1000.0, "Hz", "the simulation steps at 1 kHz"),
        "drop_prob": Range(0.0, 0.9, "", "per sample; at 0.9 one sample in ten is left"),
        "burst_prob": Range(0.0, 0.5, "", "per sample; a burst loses burst_mean samples"),
        "burst_mean": Range(1.0, 10_000.0, "samples", "a geometric mean is >= 1; 10 s at 1 kHz"),
        "jitter_s": Range(0.0, 0.1, "s", "std; at most a tenth of 1 / rate_hz: stamps keep order"),
        "log_delay_s": Range(0.0, 1.0, "s", "a logger a second behind"),
        "log_delay_jitter_s": Range(0.0, 0.1, "s", "std of that delay"),
        "start_offset_max_s": Range(0.0, 10.0, "s", "with truncate_max_s: below the walk"),
        "truncate_max_s": Range(0.0, 10.0, "s", "with start_offset_max_s: below the walk"),
        "position_noise": Range(0.0, 0.1, "rad", "std; 5.7 degrees"),
        "velocity_noise": Range(0.0, 10.0, "rad/s", "std; faster than any joint moves"),
        "effort_noise": Range(0.0, 100.0, "N m", "std; a quarter of the largest effort"),
        "base_noise": Range(0.0, 0.1, "m", "std; 10 cm"),
        "imu_orientation_noise": Range(0.0, 0.1, "rad", "std per axis; 5.7 degrees"),
        "imu_orientation_bias": Range(0.0, 0.2, "rad", "std per axis, once per run"),
        "imu_gyro_noise": Range(0.0, 1.0, "rad/s", "std per axis"),
        "imu_gyro_bias": Range(0.0, 0.1, "rad/s", "std per axis, once per run"),
        "imu_accel_noise": Range(0.0, 10.0, "m/s^2", "std per axis; 1 g"),
        "imu_accel_bias": Range(0.0, 2.0, "m/s^2", "std per axis, once per run"),
        "ft_force_noise": Range(0.0, 100.0, "N", "std per axis; a ninth of the robot's weight"),
        "ft_force_bias": Range(0.0, 100.0, "N", "std per axis, once per run"),
        "ft_torque_noise": Range(0.0, 20.0, "N m", "std per axis"),
        "ft_torque_bias": Range(0.0, 20.0, "N m", "std per axis, once per run"),
        "epoch_ns": Range(0, 4_102_444_800_000_000_000, "ns", "1970 to 2100 (UTC): int64 room"),
    },
    "gait": {
        "step_length": Range(0.0, 0.25, "m", "0.3 m falls: 0.80 m legs reach 0.28 m ahead"),
        "single_s": Range(0.2, 5.0, "s", "0.1 s steps fall; 5 s, a slow step"),
        "double_s": Range(0.1, 5.0, "s", "a tenth of a second to a long pause"),
        "swing_height": Range(0.0, 0.3, "m", "up to well over a stair's rise"),
        "stand_start_s": Range(0.1, 10.0, "s", "keep >= 1.5 s: the ZMP preview looks 1.6 s ahead"),
        "stand_end_s": Range(0.1, 10.0, "s", "a tenth of a second to 10 s"),
    },
    "scenario": {
        "steps": Range(1, 50, "steps", "1 to 50 steps: 7.5 m at 0.15 m"),
    },
}

#: Effective inertia (kg m^2) about each joint's axis, the other joints held: the diagonal of
#: the robot's mass matrix in the rest pose (PyBullet's calculateMassMatrix; a test recomputes it).
JOINT_INERTIA: dict[str, float] = {
    "l_leg_hpz": 0.05938, "l_leg_hpx": 3.731, "l_leg_hpy": 3.163, "l_leg_kny": 0.6454,
    "l_leg_aky": 0.01553, "l_leg_akx": 0.009335,
    "r_leg_hpz": 0.05938, "r_leg_hpx": 3.731, "r_leg_hpy": 3.163, "r_leg_kny": 0.6454,
    "r_leg_aky": 0.01553, "r_leg_akx": 0.009335,
    "back_bkz": 5.228, "back_bky": 4.468, "back_bkx": 7.174, "neck_ry": 0.01275,
    "l_arm_shy": 1.438, "l_arm_shx": 1.794, "l_arm_ely": 0.03971, "l_arm_elx": 0.3515,
    "l_arm_wry": 0.003, "l_arm_wrx": 0.02957,
    "r_arm_shy": 1.438, "r_arm_shx": 1.794, "r_arm_ely": 0.03971, "r_arm_elx": 0.3515,
    "r_arm_wry": 0.003, "r_arm_wrx": 0.02957,
}  # fmt: skip

#: PyBullet integrates joint damping explicitly, so at the physics step dt a damping c diverges
#: once c dt reaches about 0.4-1 times the joint's inertia (measured on 3-step walks: the knee,
#: 0.645 kg m^2, walks at 200 N m s/rad and diverges at 300; an ankle, 0.0155, diverges at 200,
#: a wrist, 0.003, walks at 0.9). A damping fault is held to this share: c <= 0.3 I / dt.
DAMPING_STEP_RATIO = 0.3

#: The longest name (bytes of UTF-8) a scenario may have: names become file names
#: (`<name>_seed<S>.<ext>`, `<file>.truth.json`), which most file systems cap at 255 bytes.
MAX_NAME_BYTES = 64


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
    #: push: how long the force acts (s) and its horizontal direction (degrees from +x, the
    #: walking direction, toward +y, the robot's left: 90 pushes it to its left).
    duration_s: float = 0.1
    direction_deg: float = 0.0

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
    #: Log the foot force/torque sensors and the pelvis IMU (simulate/sensors.py).
    sensors: bool = True
    #: Their noise: white-noise std per sample and a per-run bias's std, per axis. IMU:
    #: orientation (rad, a small rotation in the pelvis frame), gyro (rad/s), accelerometer
    #: (m/s^2), the order of a MEMS IMU's at 1 kHz (gyro 0.3 deg/s noise, 0.03 deg/s bias;
    #: accelerometer 20 mg noise, 5 mg bias). Foot sensors: force (N), torque (N m), the
    #: order of a six-axis load cell of 2-4 kN range (about 0.1 % of range noise, 0.3 % drift).
    imu_orientation_noise: float = 1e-3
    imu_orientation_bias: float = 2e-3
    imu_gyro_noise: float = 5e-3
    imu_gyro_bias: float = 5e-4
    imu_accel_noise: float = 0.2
    imu_accel_bias: float = 0.05
    ft_force_noise: float = 2.0
    ft_force_bias: float = 5.0
    ft_torque_noise: float = 0.2
    ft_torque_bias: float = 0.5
    #: Shuffle the joint order of each JointState message, as some drivers do.
    permute_names: bool = True
    #: Stamp clock of sim t = 0 is epoch_ns plus a per-run offset of up to 1000 s.
    epoch_ns: int = 1_700_000_000_000_000_000

    def as_dict(self) -> dict[str, Any]:
        """The options as a JSON-ready dict."""
        return asdict(self)


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario. Its name is a plain file name (`check_file_name`), even
    for one built in code: runs are written to files named after it."""

    name: str
    behavior: str = "walk"
    steps: int = 6
    faults: tuple[Fault, ...] = ()
    recording: RecordingOptions = field(default_factory=RecordingOptions)
    source: str | None = None
    #: Overrides of the walk's timing and geometry (the [gait] table; see GaitParams).
    gait: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        check_file_name(self.name, "scenario name")

    def gait_params(self) -> GaitParams:
        """The walk parameters: GaitParams' defaults, the scenario's steps and [gait] table."""
        return GaitParams(steps=self.steps, **dict(self.gait))


def scenario_dir() -> Path:
    """The shipped scenarios, `datasets/scenarios/`."""
    return datasets_dir("scenarios")


# --- names ----------------------------------------------------------------------------------


def _name_problem(name: str) -> str | None:
    """Why `name` cannot be a plain file name, or None when it can."""
    if not name.isprintable():
        return "it must be printable (no tab, newline or other control character)"
    for sep in ("/", "\\"):
        if sep in name:
            return f"it must not hold {sep!r}"
    if ".." in name:
        return "it must not hold '..'"
    if name.startswith("."):
        return "it must not start with '.'"
    size = len(name.encode("utf-8"))
    if size > MAX_NAME_BYTES:
        return f"it must be at most {MAX_NAME_BYTES} bytes in UTF-8, not {size}"
    return None


def check_file_name(name: Any, what: str, error: type[Exception] = ScenarioError) -> str:
    """`name`, once checked to be a plain file name: a non-empty, printable string with no
    '/' or '\\', no '..', no leading '.', at most MAX_NAME_BYTES bytes of UTF-8.

    what: the field, for the message ("my.toml: field 'name'"); error: the exception raised.
    """
    if not isinstance(name, str) or not name:
        raise error(f"{what} must be a non-empty string, got {name!r}")
    problem = _name_problem(name)
    if problem is not None:
        shown = repr(name if len(name) <= 40 else name[:40] + "...")
        raise error(f"{what} is {shown}: {problem} (the name becomes part of file names)")
    return name


# --- numbers --------------------------------------------------------------------------------


def _number(where: str, key: str, value: Any, *, integer: bool = False) -> float:
    ok = isinstance(value, int) if integer else isinstance(value, int | float)
    if isinstance(value, bool) or not ok or not math.isfinite(value):
        kind = "an integer" if integer else "a finite number"
        raise ScenarioError(f"{where}: field '{key}' must be {kind}, got {value!r}")
    return value


def _show(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _bounded(
    where: str,
    key: str,
    value: Any,
    bounds: Range,
    *,
    label: str | None = None,
    integer: bool = False,
    high: float | None = None,
    unit: str | None = None,
) -> float:
    """Field `key`'s `value`, once checked to be a number within `bounds` (or [low, high]).

    label: the name in the range message (default `key`); unit: its unit there (default the
    range's); integer: the value must be an integer.
    """
    number = _number(where, key, value, integer=integer)
    low, top = bounds.low, bounds.high if high is None else high
    if not low <= number <= top:
        unit = bounds.unit if unit is None else unit
        raise ScenarioError(
            f"{where}: value {_show(number)} out of range [{_show(low)}, {_show(top)}] for "
            f"{label or key}" + (f" ({unit})" if unit else "")
        )
    return number


# --- faults ---------------------------------------------------------------------------------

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


def _fault_value(where: str, kind: str, value: Any, joint: str | None) -> float:
    """A fault's value in its kind's range; a damping also within DAMPING_STEP_RATIO of its
    joint's inertia per physics step (beyond, PyBullet's damping diverges)."""
    bounds = RANGES["value"][kind]
    if kind != "joint_damping" or joint is None:
        return float(_bounded(where, "value", value, bounds, label=kind))
    dt, inertia = GaitParams().dt, JOINT_INERTIA[joint]
    high = min(bounds.high, float(f"{DAMPING_STEP_RATIO * inertia / dt:.4g}"))  # as shown
    unit = f"N m s/rad; {DAMPING_STEP_RATIO:g} x {inertia:g} kg m^2 / {dt:g} s on {joint}"
    return float(_bounded(where, "value", value, bounds, label=kind, high=high, unit=unit))


def _parse_fault(where: str, table: Any, steps: int, length_s: float) -> Fault:
    """One [[faults]] table; steps and length_s (s) of the walk bound `step` and `onset_s`."""
    kind = _fault_kind(where, table)
    need, _ = FAULT_KINDS[kind]
    bounds = RANGES["faults"]
    values: dict[str, Any] = {"kind": kind}
    for key in ("joint", "link"):
        if key in need:
            values[key] = _target(where, table, key)
    if "value" in need:
        values["value"] = _fault_value(where, kind, table["value"], values.get("joint"))
    values["onset_s"] = float(
        _bounded(where, "onset_s", table.get("onset_s", 0.0), bounds["onset_s"],
                 high=length_s, unit=f"s; the walk lasts {length_s:g} s")
    )  # fmt: skip
    if kind == "trip":
        values["step"] = int(
            _bounded(where, "step", table.get("step", 4), bounds["step"], integer=True,
                     high=steps, unit=f"the walk has {steps} steps")
        )  # fmt: skip
    # The optional sizes and durations (check_keys kept them to their kind).
    for key in ("height_m", "length_m", "width_m", "duration_s", "direction_deg"):
        if key in table:
            values[key] = float(_bounded(where, key, table[key], bounds[key]))
    return Fault(**values)


def _parse_faults(source: str, raw: Any, steps: int, length_s: float) -> tuple[Fault, ...]:
    """The [[faults]] array: each fault checked, at most one trip."""
    if not isinstance(raw, list):
        raise ScenarioError(f"{source}: field 'faults' must be an array of tables ([[faults]])")
    faults = tuple(
        _parse_fault(f"{source}: faults[{i}]", table, steps, length_s)
        for i, table in enumerate(raw)
    )
    if sum(f.kind == "trip" for f in faults) > 1:
        raise ScenarioError(f"{source}: field 'faults': at most one 'trip' per scenario")
    return faults


# --- [recording] and [gait] -----------------------------------------------------------------


def _parse_recording(source: str, table: Any, length_s: float) -> RecordingOptions:
    """The [recording] table; length_s (s): the walk's length, which the logger's start offset
    and truncation must leave room in."""
    where = f"{source}: [recording]"
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} must be a table")
    check_keys(table, (f.name for f in fields(RecordingOptions)), where, ScenarioError)
    values: dict[str, Any] = {}
    for key, value in table.items():
        default = getattr(RecordingOptions(), key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ScenarioError(f"{where}: field '{key}' must be true or false")
            values[key] = value
            continue
        integer = isinstance(default, int)
        number = _bounded(where, key, value, RANGES["recording"][key], integer=integer)
        values[key] = number if integer else float(number)
    options = RecordingOptions(**values)
    _check_recording_together(where, options, length_s)
    return options


def _check_recording_together(where: str, options: RecordingOptions, length_s: float) -> None:
    """The [recording] bounds that depend on other fields: the jitter on the sample rate, the
    logger's start offset and truncation on the walk's length (s)."""
    dt = 1.0 / options.rate_hz
    _bounded(where, "jitter_s", options.jitter_s, RANGES["recording"]["jitter_s"],
             high=0.1 * dt, unit=f"s; a tenth of the {dt:g} s sample interval")  # fmt: skip
    cut = options.start_offset_max_s + options.truncate_max_s
    if cut >= length_s:
        raise ScenarioError(
            f"{where}: start_offset_max_s + truncate_max_s = {cut:g} s must be below the "
            f"walk's length, {length_s:g} s"
        )


#: [gait] keys a scenario may set (s, m); the rest of GaitParams is fixed.
GAIT_KEYS = tuple(RANGES["gait"])


def _parse_gait(source: str, table: Any) -> tuple[tuple[str, float], ...]:
    where = f"{source}: [gait]"
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} must be a table")
    check_keys(table, GAIT_KEYS, where, ScenarioError)
    return tuple(
        sorted(
            (key, float(_bounded(where, key, value, RANGES["gait"][key])))
            for key, value in table.items()
        )
    )


#: Top-level keys of a scenario file.
SCENARIO_KEYS = ("name", "behavior", "steps", "faults", "recording", "gait", "description")


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML `text`; `source` names it in errors.

    Order: the name, behaviour and steps, then [gait] (the walk's length bounds the faults'
    onsets and the recording's cuts), the faults and [recording].
    """
    data = parse_toml(text, source, ScenarioError)
    check_keys(data, SCENARIO_KEYS, source, ScenarioError)
    name = check_file_name(data.get("name"), f"{source}: field 'name'")
    behavior = data.get("behavior", "walk")
    if behavior != "walk":
        raise ScenarioError(f"{source}: field 'behavior' is {behavior!r}; expected 'walk'")
    steps = int(
        _bounded(source, "steps", data.get("steps", 6), RANGES["scenario"]["steps"], integer=True)
    )
    gait = _parse_gait(source, data.get("gait", {}))
    length_s = GaitParams(steps=steps, **dict(gait)).duration_s
    faults = _parse_faults(source, data.get("faults", []), steps, length_s)
    recording = _parse_recording(source, data.get("recording", {}), length_s)
    return Scenario(name, behavior, steps, faults, recording, source, gait)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read a scenario: a path to a .toml file, or the name of one in `scenario_dir()`."""
    path, text = read_named_toml(name_or_path, scenario_dir(), "scenario", ScenarioError)
    return parse_scenario(text, str(path))
