"""Fixtures for the simulator's tests: reduced walks, a private cache, synthetic runs."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from trajcheck.simulate import JOINT_NAMES, RunResult, Scenario, parse_scenario, simulate_run

#: Reduced walks for the default test run: 3 steps, short stands (6.3 s of simulation).
REDUCED = "steps = 3\n[gait]\nstand_start_s = 1.5\nstand_end_s = 1.5\n"

FAULTS = {
    "normal": "",
    "mass_x3": '[[faults]]\nkind = "link_mass_scale"\nlink = "l_lleg"\nvalue = 3.0\n',
    "knee_degraded": (
        '[[faults]]\nkind = "joint_damping"\njoint = "l_leg_kny"\nvalue = 20.0\n'
        '[[faults]]\nkind = "joint_friction"\njoint = "l_leg_kny"\nvalue = 20.0\n'
    ),
    # The 2nd swing of 3: a full stride (a trip in the closing step is caught, not a fall).
    "trip_fall": '[[faults]]\nkind = "trip"\nstep = 2\n',
}


def reduced(name: str, extra: str = "") -> Scenario:
    """The shipped scenario `name` at reduced length."""
    return parse_scenario(f'name = "{name}"\n{REDUCED}{FAULTS[name]}{extra}', f"<{name}>")


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Nominal passes go to a fresh folder: the tests compute what they use."""
    mp = pytest.MonkeyPatch()
    mp.setenv("TRAJCHECK_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


_RUNS: dict[tuple[str, int], RunResult] = {}


@pytest.fixture(scope="session")
def sim_run():
    """sim_run(name, seed) -> RunResult of a reduced scenario, simulated once per session."""

    def get(name: str, seed: int) -> RunResult:
        if (name, seed) not in _RUNS:
            _RUNS[name, seed] = simulate_run(reduced(name), seed)
        return _RUNS[name, seed]

    return get


def synthetic_run(scenario: Scenario, seconds: float = 2.0, seed: int = 0) -> RunResult:
    """A RunResult with known smooth signals and no physics (for recorder/writer tests)."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds / 0.001) + 1) * 0.001
    J = len(JOINT_NAMES)
    phase = rng.uniform(0, np.pi, J)
    q = 0.3 * np.sin(t[:, None] + phase)
    qd = 0.3 * np.cos(t[:, None] + phase)
    effort = 50.0 * np.sin(2 * t[:, None] + phase)
    T = len(t)
    pitch = 0.05 * np.sin(t)
    quat = np.stack([np.zeros(T), np.sin(pitch / 2), np.zeros(T), np.cos(pitch / 2)], axis=1)
    base_pos = np.stack([0.1 * t, np.zeros(T), 0.88 + 0.01 * np.sin(t)], axis=1)
    lin = np.stack([np.full(T, 0.1), np.zeros(T), 0.01 * np.cos(t)], axis=1)
    ang = np.stack([np.zeros(T), 0.05 * np.cos(t), np.zeros(T)], axis=1)
    truth = {
        "steps": scenario.steps,
        "faults": [f.as_table() for f in scenario.faults],
        "fault_onset_s": min((f.onset_s for f in scenario.faults), default=None),
        "fall_start_s": None,
        "trip_contact_s": None,
        "anomalous_intervals_s": [],
        "start_delay_s": 0.0,
        "gait": {},
        "planned_distance_m": 0.0,
    }
    if truth["fault_onset_s"] is not None:
        truth["anomalous_intervals_s"] = [[truth["fault_onset_s"], float(t[-1])]]
    # Feet that trade the weight back and forth, with smooth shear and torques.
    share = 0.5 + 0.4 * np.sin(2 * np.pi * 0.5 * t)
    wrench = np.zeros((T, 2, 6))
    wrench[:, 0, 2], wrench[:, 1, 2] = 890.0 * share, 890.0 * (1 - share)
    wrench[:, :, [0, 1, 3, 4, 5]] = 5.0 * np.sin(3 * t[:, None, None] + phase[:10].reshape(2, 5))
    return RunResult(
        scenario, seed, t, q, qd, effort, q.copy(), base_pos, quat, lin, ang, truth, wrench
    )


@pytest.fixture(scope="session")
def make_reduced():
    """make_reduced(name, extra="") -> the shipped scenario `name` at reduced length."""
    return reduced


@pytest.fixture(scope="session")
def make_synthetic():
    """make_synthetic(scenario, seconds=2.0, seed=0) -> a RunResult without physics."""
    return synthetic_run
