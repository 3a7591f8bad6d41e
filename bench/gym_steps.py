"""Steps a second of hisar/CameraPositioning-v0, headless, and where a step's time goes.

    python -m bench.gym_steps [--seconds 5]

Runs episodes with a centring policy (the view moves: one QP every control cycle) and with zero
actions (holding still: no QP), at 1 and 5 control cycles a step (5 is the environment's default,
a 100 Hz policy). A step's time is split into the Simulation's cycles (of which the QP solver's own
call, ``QPResult.solve_time``), the task's construction, and the environment's own work (observation,
reward, clipping), by timing the same run: the figures are of one sitting, compare them as ratios.
Target: ≥ 1,000 steps a second on a 2-core machine (issue 23).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bench.common import Row
from hisar.gym import CameraPositioningEnv
from hisar.gym import camera_positioning as module

TARGET_STEPS_PER_S = 1000.0


def centring(observation: np.ndarray) -> np.ndarray:
    x, y = observation[-2:]
    return np.clip(np.array([3 * x, -3 * y]), -1, 1).astype(np.float32)


def still(observation: np.ndarray) -> np.ndarray:
    return np.zeros(2, dtype=np.float32)


def measure(frame_skip: int, policy: Callable[[np.ndarray], np.ndarray], seconds: float) -> dict[str, float]:
    env = CameraPositioningEnv(frame_skip=frame_skip)
    clock = {"sim": 0.0, "qp": 0.0, "task": 0.0, "reset": 0.0}
    real_build = module.build_task

    def timed_build(*args, **kwargs):  # type: ignore[no-untyped-def]
        start = time.perf_counter()
        task = real_build(*args, **kwargs)
        clock["task"] += time.perf_counter() - start
        return task

    module.build_task = timed_build
    steps, episodes = 0, 0
    try:
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            t = time.perf_counter()
            observation, _ = env.reset(seed=episodes)
            clock["reset"] += time.perf_counter() - t
            sim_step = env.sim.step

            def timed_step(task, _step=sim_step):  # type: ignore[no-untyped-def]
                t0 = time.perf_counter()
                report = _step(task)
                clock["sim"] += time.perf_counter() - t0
                clock["qp"] += report.qp.solve_time
                return report

            env.sim.step = timed_step  # type: ignore[method-assign]
            for _ in range(300):
                observation, _, terminated, _, _ = env.step(policy(observation))
                steps += 1
                if terminated:
                    break
            episodes += 1
        total = time.perf_counter() - start
    finally:
        module.build_task = real_build
    per_step = lambda key: clock[key] / steps * 1e6  # noqa: E731
    env_own = (total - clock["reset"]) / steps * 1e6 - per_step("sim") - per_step("task")
    return {
        "steps_per_s": steps / total,
        "step_us": total / steps * 1e6,
        "sim_us": per_step("sim"),
        "qp_us": per_step("qp"),
        "task_us": per_step("task"),
        "env_us": env_own,
        "reset_us_per_step": per_step("reset"),
        "episodes": episodes,
    }


def run(seconds: float) -> tuple[list[Row], str, dict[str, Any]]:
    """bench.run's section: the centring policy's steps a second, one and five cycles a step."""
    rows, data = [], {}
    for frame_skip in (1, 5):
        m = measure(frame_skip, centring, seconds)
        data[f"frame_skip_{frame_skip}"] = m
        rows.append(
            Row("gym", f"steps/s, {frame_skip} cycle(s) a step", m["steps_per_s"], "/s", TARGET_STEPS_PER_S, ">=")
        )
    return rows, "", data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per configuration")
    args = parser.parse_args()
    print("policy    cycles/step  steps/s   step µs = cycles µs (QP solver) + task µs + env µs + reset µs/step")
    for frame_skip in (1, 5):
        for name, policy in (("centring", centring), ("still", still)):
            m = measure(frame_skip, policy, args.seconds)
            verdict = "meets" if m["steps_per_s"] >= TARGET_STEPS_PER_S else "below"
            print(
                f"{name:9s} {frame_skip:11d}  {m['steps_per_s']:7.0f}   {m['step_us']:7.0f} = {m['sim_us']:6.0f}"
                f" ({m['qp_us']:4.0f}) + {m['task_us']:4.0f} + {m['env_us']:4.0f} + {m['reset_us_per_step']:4.0f}"
                f"   [{verdict} {TARGET_STEPS_PER_S:.0f}/s; {m['episodes']} episodes]"
            )


if __name__ == "__main__":
    main()
