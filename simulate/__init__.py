"""Simulator: an Atlas-like humanoid in PyBullet that walks, fails on demand, logs like a robot."""

from __future__ import annotations

from typing import TYPE_CHECKING

from trajcheck.core.lazy import alias_moved_modules, lazy_exports
from trajcheck.core.robot import JOINT_NAMES, LINK_NAMES, ROBOT_NAME, robot_urdf_path
from trajcheck.simulate.errors import (
    KinematicsError,
    RecordingError,
    ScenarioError,
    SimulateError,
)

if TYPE_CHECKING:
    from trajcheck.core.kinematics import CenterOfMass
    from trajcheck.simulate.gait import GaitParams, GaitPlan, plan_walk
    from trajcheck.simulate.pipeline import run_seed, simulate, simulate_one
    from trajcheck.simulate.recorder import TRUTH_SCHEMA, RecordedRun, record
    from trajcheck.simulate.run import RunResult, simulate_run
    from trajcheck.simulate.scenario import (
        FAULT_KINDS,
        Fault,
        RecordingOptions,
        Scenario,
        load_scenario,
        parse_scenario,
    )
    from trajcheck.simulate.writers import FORMATS, TRUTH_KEY, write_run

# torch and pybullet load on first use, not on `import trajcheck.simulate`: every CLI command
# and every ingest process imports this package, and pybullet prints its build time to stdout.
_LAZY = {
    "GaitParams": "gait", "GaitPlan": "gait", "plan_walk": "gait",
    "CenterOfMass": "trajcheck.core.kinematics",
    "run_seed": "pipeline", "simulate": "pipeline", "simulate_one": "pipeline",
    "TRUTH_SCHEMA": "recorder", "RecordedRun": "recorder", "record": "recorder",
    "RunResult": "run", "simulate_run": "run",
    "FAULT_KINDS": "scenario", "Fault": "scenario", "RecordingOptions": "scenario",
    "Scenario": "scenario", "load_scenario": "scenario", "parse_scenario": "scenario",
    "FORMATS": "writers", "TRUTH_KEY": "writers", "write_run": "writers",
}  # fmt: skip


__getattr__ = lazy_exports(__name__, _LAZY)
# The robot description and the kinematics moved to trajcheck.core (ingest reads them too).
alias_moved_modules(
    __name__, {"robot": "trajcheck.core.robot", "kinematics": "trajcheck.core.kinematics"}
)


__all__ = [
    "FAULT_KINDS",
    "FORMATS",
    "JOINT_NAMES",
    "LINK_NAMES",
    "ROBOT_NAME",
    "TRUTH_KEY",
    "TRUTH_SCHEMA",
    "CenterOfMass",
    "Fault",
    "GaitParams",
    "GaitPlan",
    "KinematicsError",
    "RecordedRun",
    "RecordingError",
    "RecordingOptions",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "SimulateError",
    "load_scenario",
    "parse_scenario",
    "plan_walk",
    "record",
    "robot_urdf_path",
    "run_seed",
    "simulate",
    "simulate_one",
    "simulate_run",
    "write_run",
]
