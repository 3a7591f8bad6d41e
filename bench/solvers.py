"""Section 3: our whole cycle with every installed qpsolvers backend, and what each does to Eq. (6).

For each backend the jog scenario runs through the real ``Simulation``/``Teleoperator`` with
``Simulation(solver=name)`` (``SOLVER_OPTIONS`` as the controller has them: other backends run at
their defaults). Per backend:

* time: ``teleop.cycle`` (whole cycle) and ``QPResult.solve_time``;
* QP not ok: cycles whose answer the controller refused (the arm then holds still, which "meets" the
  fulcrum bound only vacuously, so a backend with refusals does not count as meeting it);
* the fulcrum: the plant's measured x, y motion of the instrument's point at the fulcrum per cycle
  (``fulcrum_point_motion``), and Eq. (6)'s linearised ‖ᶠJ_xy Δq‖ of the QP's answer;
* the plant's port distance, and how much of the commanded gaze motion was achieved.

Then a micro-benchmark on problems captured from the default backend's run: the controller's
``solve_tableau`` against qpsolvers and against piqp's and daqp's own APIs, to size the glue.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import qpsolvers
from numpy.typing import NDArray

from bench.common import Row, percentile, summary
from bench.scenario import make_teleop
from hisar.control.constraints import FULCRUM_EPSILON
from hisar.control.controller import DEFAULT_SOLVER, SOLVER_OPTIONS, Controller, QPResult
from hisar.control.tableau import Tableau
from hisar.simulation import fulcrum_point_motion
from hisar.tasks import Mode
from hisar.teleop import TeleopReport

SECTION = "solvers"
CAPTURE_EVERY = 10  # cycles between captured problems for the micro-benchmark
# Eq. (6)'s box |x|, |y| <= ε_f/√2 puts a corner answer at ‖(x, y)‖ = ε_f exactly: allow rounding only.
ROUNDING = 1e-9


# Options that make the backends the controller leaves at their defaults meet Eq. (6) (an experiment:
# these are not the controller's SOLVER_OPTIONS; the variants are labelled "tuned").
TUNED_OPTIONS: dict[str, dict[str, float]] = {
    "daqp": {"primal_tol": 1e-10},
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
}


@dataclass(frozen=True)
class Variant:
    label: str
    solver: str
    options: dict[str, float] | None = None  # None: the controller's SOLVER_OPTIONS


def variants() -> list[Variant]:
    out = [Variant(s, s) for s in qpsolvers.available_solvers]
    out += [Variant(f"{s} tuned", s, o) for s, o in TUNED_OPTIONS.items() if s in qpsolvers.available_solvers]
    return out


@contextmanager
def options_of(variant: Variant) -> Iterator[None]:
    """SOLVER_OPTIONS as the variant wants them, for the duration of one cycle."""
    if variant.options is None:
        yield
        return
    saved = SOLVER_OPTIONS.get(variant.solver)
    SOLVER_OPTIONS[variant.solver] = variant.options
    try:
        yield
    finally:
        if saved is None:
            del SOLVER_OPTIONS[variant.solver]
        else:
            SOLVER_OPTIONS[variant.solver] = saved


@dataclass
class SolverRun:
    variant: Variant
    cycle: list[float] = field(default_factory=list)  # s
    solve: list[float] = field(default_factory=list)  # s
    not_ok: dict[str, int] = field(default_factory=dict)  # status -> cycles
    max_fulcrum_xy: float = 0.0  # m, plant
    max_linear_xy: float = 0.0  # m, ‖ᶠJ_xy Δq‖ of the QP answer
    max_port_distance: float = 0.0  # m
    achieved: float = 0.0
    commanded: float = 0.0
    problems: list[Tableau] = field(default_factory=list)

    @property
    def progress(self) -> float:
        """Σ actual·commanded / Σ ‖commanded‖²: 1 = the gaze did what was asked."""
        return self.achieved / self.commanded if self.commanded else float("nan")

    @property
    def meets_bound(self) -> bool:
        bound = FULCRUM_EPSILON * (1 + ROUNDING)
        return not self.not_ok and self.max_fulcrum_xy <= bound and self.max_linear_xy <= bound

    def record(self, report: TeleopReport, elapsed: float) -> None:
        cycle = report.cycle_report
        self.cycle.append(elapsed)
        self.solve.append(cycle.qp.solve_time)
        if not cycle.qp.ok:
            self.not_ok[cycle.qp.status] = self.not_ok.get(cycle.qp.status, 0) + 1
        self.max_fulcrum_xy = max(self.max_fulcrum_xy, float(np.linalg.norm(fulcrum_point_motion(cycle)[:2])))
        linear = float(np.linalg.norm(cycle.context.jacobian("f")[:2] @ cycle.qp.dq))
        self.max_linear_xy = max(self.max_linear_xy, linear)
        self.max_port_distance = max(self.max_port_distance, cycle.plant.port_distance)
        self.achieved += float(report.delta_g_x @ report.delta_g_x_d)
        self.commanded += float(report.delta_g_x_d @ report.delta_g_x_d)


def run_variants(chosen: list[Variant], cycles_per_mode: int) -> list[SolverRun]:
    """All variants in lockstep, cycle by cycle, so a change in background load hits them alike."""
    runs = [SolverRun(v) for v in chosen]
    for mode in Mode:
        sims = [make_teleop(mode, solver=v.solver) for v in chosen]
        for run, (teleop, _) in zip(runs, sims, strict=True):
            if run.variant.label == DEFAULT_SOLVER:
                _capture(teleop.sim.controller, run.problems)
        for i in range(cycles_per_mode):
            for run, (teleop, driver) in zip(runs, sims, strict=True):
                driver.before_cycle(i)
                with options_of(run.variant):
                    start = time.perf_counter()
                    report = teleop.cycle()
                    elapsed = time.perf_counter() - start
                run.record(report, elapsed)
    return runs


def _capture(controller: Controller, problems: list[Tableau]) -> None:
    """Keep a copy of every CAPTURE_EVERY-th problem the controller solves (its tableau is reused)."""
    original = controller.solve_tableau
    calls = [0]

    def capturing(problem: Tableau) -> QPResult:
        calls[0] += 1
        if calls[0] % CAPTURE_EVERY == 0:
            problems.append(problem.copy())
        return original(problem)

    controller.solve_tableau = capturing  # type: ignore[method-assign]


# -- direct backend calls, for sizing the qpsolvers and controller glue ------------------------


def _piqp_fresh(p: Tableau) -> NDArray[np.float64]:
    import piqp

    solver = piqp.DenseSolver()
    for key, value in SOLVER_OPTIONS.get("piqp", {}).items():
        setattr(solver.settings, key, value)
    P, c = p.cost()
    G, h = p.active_rows()
    solver.setup(P, c, None, None, G, h, None, p.lb, p.ub)
    solver.solve()
    return solver.result.x


def _daqp_direct(p: Tableau) -> NDArray[np.float64]:
    import daqp

    m = p.G.shape[0]
    upper = np.concatenate([p.ub, np.full(m, 1e30)])
    lower = np.concatenate([p.lb, p.h])
    P, c = p.cost()
    x, _, _, _ = daqp.solve(P, c, p.G, upper, lower, np.zeros(7 + m, dtype=np.intc), **SOLVER_OPTIONS.get("daqp", {}))
    return x


def _qpsolvers(solver: str) -> Callable[[Tableau], NDArray[np.float64]]:
    def solve(p: Tableau) -> NDArray[np.float64]:
        P, c = p.cost()
        G, h = p.active_rows()
        problem = qpsolvers.Problem(P, c, -G, -h, lb=p.lb, ub=p.ub)
        return qpsolvers.solve_problem(problem, solver=solver, **SOLVER_OPTIONS.get(solver, {})).x

    return solve


def micro_benchmark(problems: list[Tableau], repeats: int = 3) -> dict[str, dict[str, float]]:
    """µs per call (median, p99) and the largest difference from the controller's answer."""
    candidates: dict[str, Callable[[Tableau], NDArray[np.float64]]] = {}
    for solver in ("piqp", "daqp"):
        if solver in qpsolvers.available_solvers:
            controller = Controller(solver)
            candidates[f"Controller.solve_tableau ({solver})"] = lambda p, c=controller: c.solve_tableau(p).dq
            candidates[f"qpsolvers.solve_problem ({solver})"] = _qpsolvers(solver)
    if "piqp" in qpsolvers.available_solvers:
        candidates["piqp.DenseSolver direct (setup+solve)"] = _piqp_fresh
    if "daqp" in qpsolvers.available_solvers:
        candidates["daqp.solve direct"] = _daqp_direct
    reference = [Controller(DEFAULT_SOLVER).solve_tableau(p).dq for p in problems]
    out = {}
    for name, fn in candidates.items():
        times, error = [], 0.0
        for _ in range(repeats):
            for p, ref in zip(problems, reference, strict=True):
                start = time.perf_counter()
                x = fn(p)
                times.append(time.perf_counter() - start)
                error = max(error, float(np.max(np.abs(np.asarray(x) - ref))))
        us = np.asarray(times) * 1e6
        out[name] = {"median_us": float(np.median(us)), "p99_us": percentile(us, 99), "max_abs_diff_rad": error}
    return out


def run(cycles_per_mode: int) -> tuple[list[Row], str, dict[str, object]]:
    runs = run_variants(variants(), cycles_per_mode)
    rows: list[Row] = []
    lines = [
        f"{'backend':14s} {'cycle med':>10s} {'cycle p99':>10s} {'solve med':>10s} {'QP not ok':>10s} "
        f"{'fulcrum xy':>11s} {'J_f xy Δq':>11s} {'port dist':>10s} {'progress':>9s}  meets 1e-7 m",
        f"{'':14s} {'µs':>10s} {'µs':>10s} {'µs':>10s} {'cycles':>10s} {'m':>11s} {'m':>11s} {'m':>10s} {'':>9s}",
    ]
    for r in runs:
        refused = sum(r.not_ok.values())
        excess_ppm = (r.max_linear_xy / FULCRUM_EPSILON - 1) * 1e6
        if r.meets_bound:
            why = ""
        elif refused:
            why = f"; fails: {refused} answers refused by the controller"
        else:
            why = f"; fails: ‖ᶠJ_xy Δq‖ exceeds ε_f by {excess_ppm:.2g} ppm"
        lines.append(
            f"{r.variant.label:14s} {np.median(r.cycle) * 1e6:10.1f} {percentile(r.cycle, 99) * 1e6:10.1f} "
            f"{np.median(r.solve) * 1e6:10.1f} {refused:10d} {r.max_fulcrum_xy:11.2e} {r.max_linear_xy:11.2e} "
            f"{r.max_port_distance:10.1e} {r.progress:9.3f}  {'yes' if r.meets_bound else 'no'}"
            + (f" ({', '.join(f'{k} {v}' for k, v in r.not_ok.items())})" if r.not_ok else "")
        )
        rows.append(
            Row(
                SECTION,
                f"{r.variant.label}: whole cycle median",
                float(np.median(r.cycle) * 1e6),
                "µs",
                note=f"solve {np.median(r.solve) * 1e6:.0f} µs{why}",
            )
        )
        rows.append(
            Row(
                SECTION,
                f"{r.variant.label}: max fulcrum x,y motion/cycle",
                r.max_fulcrum_xy,
                "m",
                FULCRUM_EPSILON,
                "<=",
            )
        )

    def fastest_of(candidates: list[SolverRun]) -> SolverRun | None:
        meeting = [r for r in candidates if r.meets_bound]
        return min(meeting, key=lambda r: float(np.median(r.cycle))) if meeting else None

    fastest = fastest_of([r for r in runs if r.variant.options is None])
    fastest_tuned = fastest_of(runs)
    lines.append("")
    lines.append(
        f"fastest meeting the bound as configured: {fastest.variant.label if fastest else 'none'}; "
        f"with the tuned variants: {fastest_tuned.variant.label if fastest_tuned else 'none'}; "
        f"controller default: {DEFAULT_SOLVER}, SOLVER_OPTIONS={SOLVER_OPTIONS}"
    )
    for label, best in (("as configured", fastest), ("incl. tuned", fastest_tuned)):
        if best is not None:
            median = float(np.median(best.cycle) * 1e6)
            rows.append(Row(SECTION, f"fastest meeting the bound ({label}): {best.variant.label}", median, "µs"))
    problems = next((r.problems for r in runs if r.problems), [])
    micro = micro_benchmark(problems) if problems else {}
    if micro:
        lines.append("")
        lines.append(f"per-call cost on {len(problems)} captured problems (µs median / p99, max |Δx| vs controller):")
        for name, m in micro.items():
            lines.append(f"  {name:42s} {m['median_us']:8.1f} / {m['p99_us']:8.1f}   {m['max_abs_diff_rad']:.1e} rad")
            rows.append(Row(SECTION, f"call: {name}, median", m["median_us"], "µs"))
    data: dict[str, object] = {
        "cycles_per_mode": cycles_per_mode,
        "default_solver": DEFAULT_SOLVER,
        "solver_options": SOLVER_OPTIONS,
        "fastest_meeting_bound": fastest.variant.label if fastest else None,
        "fastest_meeting_bound_incl_tuned": fastest_tuned.variant.label if fastest_tuned else None,
        "tuned_options": TUNED_OPTIONS,
        "backends": {
            r.variant.label: {
                "cycle_us": summary(r.cycle, 1e6),
                "solve_us": summary(r.solve, 1e6),
                "qp_not_ok": r.not_ok,
                "max_fulcrum_xy_m": r.max_fulcrum_xy,
                "max_linearised_fulcrum_xy_m": r.max_linear_xy,
                "max_port_distance_m": r.max_port_distance,
                "progress": r.progress,
                "meets_bound": r.meets_bound,
            }
            for r in runs
        },
        "direct_calls": micro,
    }
    return rows, "\n".join(lines), data
