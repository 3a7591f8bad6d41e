"""The scope never touches tissue (issue 22): the clearance slows, then holds, every motion at d_min.

Distances are checked exactly, at every cycle, at the state the plant is truly in (tests/clearance_check.py),
never read from the clearance's own memory.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from hisar import commands as cmd
from hisar.anatomy import load_anatomy
from hisar.control.clearance import APPROACH_SPEED, INFLUENCE, STOP_MARGIN
from hisar.modes import Mode
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator
from tests.clearance_check import ExactWatch, true_scope

DT = 0.002
D_MIN = 0.010


def teleop(**options: object) -> Teleoperator:
    return Teleoperator(Simulation(dt=DT, **options))  # type: ignore[arg-type]


def drive(t: Teleoperator, mode: Mode, direction: tuple[float, ...], seconds: float, watch: ExactWatch | None = None):  # type: ignore[no-untyped-def]
    """Hold a jog (renewed every 0.1 s) for ``seconds``; the reports."""
    if t.mode is not mode:
        t.submit(cmd.SetMode(mode))
    reports = []
    for i in range(round(seconds / DT)):
        if i % 50 == 0:
            t.submit(cmd.Jog(direction))
        reports.append(t.cycle())
        if watch is not None:
            watch.check(t.cycle_index)
    return reports


def test_the_distances_are_trimesh_s_closest_points(rng: np.random.Generator) -> None:
    """coal's nearest points (hisar.proximity), against trimesh's closest point on every triangle."""
    sim = Simulation(dt=DT)
    obstacles = {o.label: o for o in sim.keep_clear.clearance.obstacles}
    parts = load_anatomy().placed_at(sim.plant.port).tissue
    for part in parts:
        obstacle = obstacles[part.label]
        triangles = part.mesh.triangles
        lo, hi = part.mesh.bounds
        for _ in range(4):
            lens = lo + (hi - lo) * rng.uniform(size=3) + rng.normal(0, 0.02, 3)
            top = lens + np.array([0.0, 0.0, 0.15]) + rng.normal(0, 0.05, 3)
            samples = [lens] if not obstacle.shaft else [top + s * (lens - top) for s in np.linspace(0, 1, 1200)]
            closest = [trimesh.triangles.closest_point(triangles, np.tile(p, (len(triangles), 1))) for p in samples]
            sampled = min(float(np.min(np.linalg.norm(c - p, axis=1))) for c, p in zip(closest, samples, strict=True))
            nearest = obstacle.nearest(tuple(top), tuple(lens))
            if sampled < 1e-4:
                continue  # touching (or inside): no witnesses to compare
            spacing = np.linalg.norm(lens - top) / 1199 if obstacle.shaft else 0.0
            assert sampled - spacing / 2 - 1e-7 <= nearest.distance <= sampled + 1e-7, part.name
            assert math.dist(nearest.on_scope, nearest.on_obstacle) == pytest.approx(nearest.distance, abs=1e-7)


def test_a_full_speed_zoom_in_from_home_stops_at_the_clearance_and_says_so() -> None:
    t = teleop()
    watch = ExactWatch(t.sim)
    t.submit(cmd.SetSpeed(1.0))
    reports = drive(t, Mode.ZOOM_GAZE, (1.0,), 6.0, watch)
    assert not watch.inside, watch.inside
    d, label = watch.least
    assert d == pytest.approx(D_MIN, abs=1e-3) and label == "bowel"  # 10 ± 1 mm, at the bowel
    final = watch.obstacles[[o.label for o in watch.obstacles].index("bowel")].nearest(*true_scope(t.sim)).distance
    assert final == pytest.approx(D_MIN + STOP_MARGIN, abs=2e-4)
    last = reports[-1]
    assert last.tissue.status == "holding: clearance reached (10 mm to the bowel)"
    assert last.tissue.distance == pytest.approx(final, abs=1e-5) and last.tissue.part == "lens"
    assert last.blocked_by == ("holding: clearance reached (10 mm to the bowel)",)
    said = [r.refusal for r in reports if r.refusal]
    assert said == ["holding: clearance reached (10 mm to the bowel)"]  # once, as it begins
    slowing = [r for r in reports if r.tissue.status and r.tissue.status.startswith("near tissue: slowing")]
    assert slowing and slowing[0].tissue.distance > D_MIN + 0.01  # it slowed first, from further out
    # It stops, and does not slide along the tissue: in the last 2 s, held, the lens creeps the last
    # fraction of a mm to the stop (at full speed it would have gone 60 mm).
    lenses = np.array([r.cycle_report.kinematics_after.poses["c"][:3, 3] for r in reports[-1000:]])
    assert np.max(np.linalg.norm(lenses - lenses[-1], axis=1)) < 3e-4


def test_slowing_follows_the_velocity_damper() -> None:
    """Inside the influence zone the approach is ξ (d − d_s) / (d_i − d_s) per second, no faster."""
    t = teleop()
    t.submit(cmd.SetSpeed(1.0))
    drive(t, Mode.ZOOM_GAZE, (1.0,), 1.35)  # to ~25 mm from the bowel
    bowel = next(o for o in t.sim.keep_clear.clearance.obstacles if o.label == "bowel")
    before = bowel.nearest(*true_scope(t.sim)).distance
    ratios = []
    for _ in range(500):
        (report,) = drive(t, Mode.ZOOM_GAZE, (1.0,), DT)  # (one cycle; the jog renewed)
        after = bowel.nearest(*true_scope(t.sim)).distance
        allowed = APPROACH_SPEED * DT * max(0.0, before - D_MIN - STOP_MARGIN) / INFLUENCE
        assert before - after <= allowed + 2e-7  # (second order: the joints' curvature)
        if report.tissue.status:
            ratios.append((before - after) / allowed)
        before = after
    assert len(ratios) > 200 and np.median(ratios) == pytest.approx(1.0, abs=0.02)  # slowing is at the damper


def test_zooming_out_from_the_clearance_is_not_slowed() -> None:
    t = teleop()
    t.submit(cmd.SetSpeed(1.0))
    drive(t, Mode.ZOOM_GAZE, (1.0,), 4.0)
    assert t.cycle().tissue.holding
    reports = drive(t, Mode.ZOOM_GAZE, (-1.0,), 1.0)
    assert all(r.tissue.status is None for r in reports)
    speed = np.linalg.norm(reports[-1].delta_g_x[:3]) / DT
    assert speed == pytest.approx(Mode.ZOOM_GAZE.spec.max_speed, rel=0.02)


@pytest.mark.parametrize("mode", list(Mode))
def test_far_from_tissue_every_mode_moves_bit_for_bit_as_without_it(mode: Mode) -> None:
    """Away from tissue nothing changes: the same joints, cycle by cycle, as with no clearance at all."""
    runs = []
    for options in ({}, {"tissue_clearance": None}):
        t = teleop(**options)
        qs = []
        for direction in mode.spec.jog.values():
            qs += [r.cycle_report.q for r in drive(t, mode, direction, 0.6)]
        runs.append(np.array(qs))
    assert np.array_equal(runs[0], runs[1])
    assert np.max(np.abs(runs[0][-1] - runs[0][0])) > 1e-3  # (it did move)


def test_a_joint_space_goal_into_the_clearance_stops_at_it_with_a_refusal() -> None:
    """A stored view 14 mm from the bowel, then a clearance of 20 mm: going there stops at 20 mm."""
    t = teleop()
    t.submit(cmd.SetSpeed(1.0))
    while (reading := drive(t, Mode.ZOOM_GAZE, (1.0,), 0.1)[-1].tissue).distance > 0.014:
        assert t.cycle_index < 5 / DT
    assert reading.distance > 0.013
    t.submit(cmd.StoreView(1))
    drive(t, Mode.ZOOM_GAZE, (-1.0,), 1.0)
    t.sim.keep_clear.configure("default", 0.020)
    watch = ExactWatch(t.sim)
    assert t.submit(cmd.GoToView(1)) is None
    said = []
    for _ in range(2000):
        report = t.cycle()
        watch.check(t.cycle_index)
        said += [report.refusal] if report.refusal else []
        if report.motion == "idle":
            break
    assert not watch.inside, watch.inside
    assert watch.least[0] == pytest.approx(0.020 + STOP_MARGIN, abs=3e-4)
    assert said == ["view 1 stopped: clearance reached (20 mm to the bowel)"]
    assert report.motion == "idle"


def test_found_inside_the_clearance_it_moves_away_but_not_closer() -> None:
    """At home the lens is 71 mm from the bowel; with a 75 mm clearance it may only move away from it."""
    t = teleop(tissue_clearance=0.075)
    bowel = next(o for o in t.sim.keep_clear.clearance.obstacles if o.label == "bowel")
    start = bowel.nearest(*true_scope(t.sim)).distance
    assert start < 0.075
    reports = drive(t, Mode.ZOOM_GAZE, (1.0,), 0.5)
    assert bowel.nearest(*true_scope(t.sim)).distance >= start - 1e-9  # no closer
    assert reports[-1].tissue.holding and reports[-1].tissue.tissue == "bowel"
    drive(t, Mode.ZOOM_GAZE, (-1.0,), 0.5)
    assert bowel.nearest(*true_scope(t.sim)).distance > start + 0.002  # away: free


def test_a_bad_clearance_is_refused() -> None:
    with pytest.raises(ValueError, match="tissue clearance"):
        Simulation(dt=DT, tissue_clearance=-0.01)
    with pytest.raises(ValueError, match="tissue clearance"):
        Simulation(dt=DT, tissue_clearance=math.nan)


def test_the_reading_is_the_nearest_tissue_as_the_scope_moves() -> None:
    """The reading (first order between the clearance's queries) is within 0.1 mm of the exact distance
    near tissue, 1 mm further out."""
    t = teleop()
    watch = ExactWatch(t.sim)
    t.submit(cmd.SetSpeed(1.0))
    clearance = t.sim.keep_clear.clearance
    compared = 0
    moves = ((Mode.ZOOM_GAZE, (1.0,)), (Mode.PIVOT_GAZE, (1.0, 0.0)), (Mode.TRANSLATE_GAZE, (0.0, 1.0)))
    for (mode, direction), seconds in zip(moves, (1.8, 1.0, 1.0), strict=True):
        for report in drive(t, mode, direction, seconds):
            cycle = report.cycle_report  # (the reading is of the state the cycle began in)
            top, lens = clearance.scope(cycle.kinematics, cycle.context.lambda_hat)
            exact = min(o.nearest(top, lens).distance for o in watch.obstacles)
            assert report.tissue.distance == pytest.approx(exact, abs=1e-4 if exact < 0.03 else 1e-3)
            compared += exact < 0.03
    assert compared > 100  # (some of it near tissue)


def test_the_distance_is_recorded_at_the_checkpoints(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from hisar.session import SessionHeader, SessionWriter, read_session

    t = teleop()
    sim = t.sim
    header = SessionHeader(1 / DT, "daqp", sim.geometry, sim.plant.port, sim.snapshot(), t.settings())
    writer = SessionWriter(tmp_path / "s.jsonl", header, checkpoint_every=100)
    t.submit(cmd.SetSpeed(1.0))
    seen = {}
    for report in drive(t, Mode.ZOOM_GAZE, (1.0,), 1.0):
        cycle = report.cycle_report
        writer.cycle_done(report.cycle, cycle.q, cycle.estimator.lambda_hat, report.tissue.distance)
        seen[report.cycle] = report.tissue.distance
    writer.close(report.cycle)
    session = read_session(tmp_path / "s.jsonl")
    assert sorted(session.tissue_distances) == [c for c, _, _ in session.checkpoints] == list(range(99, 500, 100))
    assert all(session.tissue_distances[c] == seen[c] for c in session.tissue_distances)
    assert session.tissue_distances[499] < session.tissue_distances[99]  # (zooming in)
