"""Before a loop runs, its process has exercised the cycle: every kernel compiled, the cycle timed."""

from __future__ import annotations

import numpy as np

from hisar import jit
from hisar.calibration import ensure_ready, exercise


def test_exercising_the_cycle_moves_in_every_mode_and_leaves_every_kernel_compiled() -> None:
    times = exercise(cycles_per_mode=30)
    assert len(times) == 2 * 4 * 30 and np.all(times > 0)
    ensure_ready()  # (the arm is ready: nothing runs again)
    if jit.COMPILED:
        import hisar.control.tableau as tableau

        # A kernel the cycle reaches holds a compiled specialisation (none would mean a first-cycle compile).
        assert tableau._finish.signatures and tableau._residuals.signatures
