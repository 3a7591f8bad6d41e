"""Randomized sessions near tissue (issue 22): random modes, speeds, jogs, stored views and Home, zoom-heavy.

Each session starts from one of a few states the clearance already holds or slows (a full-speed zoom-in
from home, after a pivot or a pan), and every cycle's state is checked exactly (tests/clearance_check.py):
no cycle may have the scope inside the clearance. The slow test runs 1,000 sessions; the quick one 40.
The least distance seen is printed at the end (pytest -s).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from hisar import commands as cmd
from hisar.modes import Mode
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator
from tests.clearance_check import ExactWatch

DT = 0.002
D_MIN = 0.010
HOLD_EVERY = 50  # cycles: the browser's 10 Hz hold messages
MODES = (Mode.ZOOM_GAZE, Mode.ZOOM_GAZE, Mode.ZOOM_GAZE, Mode.TRANSLATE_GAZE, Mode.ROTATE_VIEW, Mode.PIVOT_GAZE)
LEAST: list[tuple[float, str]] = []


def start_states() -> list[tuple[dict, dict]]:  # type: ignore[type-arg]
    """(simulation snapshot, teleoperator settings) of a few states near tissue."""
    approaches = [
        [],
        [(Mode.ZOOM_GAZE, (1.0,), 4.0)],
        [(Mode.PIVOT_GAZE, (-1.0, 0.0), 1.0), (Mode.ZOOM_GAZE, (1.0,), 4.0)],
        [(Mode.PIVOT_GAZE, (0.0, -1.0), 1.2), (Mode.ZOOM_GAZE, (1.0,), 4.0)],
        [(Mode.PIVOT_GAZE, (0.0, 1.0), 1.2), (Mode.ZOOM_GAZE, (1.0,), 4.0)],
        [(Mode.TRANSLATE_GAZE, (0.0, -1.0), 1.0), (Mode.ZOOM_GAZE, (1.0,), 1.8)],
    ]
    states = []
    for moves in approaches:
        t = Teleoperator(Simulation(dt=DT))
        t.submit(cmd.SetSpeed(1.0))
        for mode, direction, seconds in moves:
            t.submit(cmd.SetMode(mode))
            for i in range(round(seconds / DT)):
                if i % HOLD_EVERY == 0:
                    t.submit(cmd.Jog(direction))
                t.cycle()
        t.end_motion()
        states.append((t.sim.snapshot(), t.settings()))
    return states


@pytest.fixture(scope="module")
def starts() -> Iterator[list[tuple[dict, dict]]]:  # type: ignore[type-arg]
    LEAST.clear()
    yield start_states()
    if LEAST:
        d, label = min(LEAST)
        print(f"\n{len(LEAST)} sessions: the least distance from the scope to tissue was {d * 1e3:.3f} mm ({label})")


def teleop_at(state: dict, settings_: dict) -> Teleoperator:  # type: ignore[type-arg]
    geometry = Simulation(dt=DT, tissue_clearance=None).geometry
    sim = Simulation.from_snapshot(state, geometry, DT, "daqp", geometry.port)
    t = Teleoperator(sim)
    t.apply_settings(settings_)
    return t


jogs = st.tuples(
    st.just("jog"),
    st.sampled_from(MODES),
    st.integers(0, 3),  # which of the mode's jog directions
    st.floats(0.2, 1.0),  # speed
    st.floats(0.05, 0.4),  # seconds held
)
goals = st.tuples(st.sampled_from(["store", "goto", "home"]), st.integers(1, 2), st.floats(0.2, 0.5))
actions = st.lists(st.one_of(jogs, jogs, jogs, goals), min_size=2, max_size=4)


def run_session(t: Teleoperator, plan: list[tuple]) -> ExactWatch:  # type: ignore[type-arg]
    watch = ExactWatch(t.sim)
    watch.check(t.cycle_index)
    for action in plan:
        if action[0] == "jog":
            _, mode, which, speed, seconds = action
            t.submit(cmd.SetMode(mode))
            t.submit(cmd.SetSpeed(speed))
            directions = list(mode.spec.jog.values())
            direction = directions[which % len(directions)]
            commands = {i: cmd.Jog(direction) for i in range(0, round(seconds / DT), HOLD_EVERY)}
            commands[round(seconds / DT)] = cmd.Jog(direction, "release")
            cycles = round(seconds / DT) + round(0.16 / DT)  # the release ramps down in 0.15 s
        else:
            verb, slot, seconds = action
            command = {"store": cmd.StoreView(slot), "goto": cmd.GoToView(slot), "home": cmd.Home()}[verb]
            commands, cycles = {0: command}, round(seconds / DT)
        for i in range(cycles):
            if i in commands:
                t.submit(commands[i])
            t.cycle()
            watch.check(t.cycle_index)
    return watch


def check(starts: list[tuple[dict, dict]], start: int, plan: list[tuple]) -> None:  # type: ignore[type-arg]
    watch = run_session(teleop_at(*starts[start % len(starts)]), plan)
    LEAST.append(watch.least)
    assert not watch.inside, watch.inside


@seed(22)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(start=st.integers(0, 5), plan=actions)
def test_random_sessions_near_tissue_never_enter_the_clearance(starts, start: int, plan) -> None:  # type: ignore[no-untyped-def]
    check(starts, start, plan)


@pytest.mark.slow
@seed(2022)
@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(start=st.integers(0, 5), plan=actions)
def test_a_thousand_random_sessions_never_enter_the_clearance(starts, start: int, plan) -> None:  # type: ignore[no-untyped-def]
    check(starts, start, plan)
