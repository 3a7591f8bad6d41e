"""One browser's weight controls: Appendix I's H, M, L and the joint smoothness, live while driving.

Section 4: "other choices of weights could be used to force errors in certain DOF to become smaller at
the expense of errors in other DOF". The inputs are number fields bounded to what hisar.weights allows,
so the message gate refuses a value outside them (NaN, negative, zero, huge) before any callback runs;
what passes becomes one SetWeights command through the input seam (the driver's only), which the loop
applies between cycles and records. Watchers see the weights in force, and cannot change them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from hisar import commands as cmd
from hisar.weights import PAPER_WEIGHTS, SMOOTH_MAX, WEIGHT_MAX, WEIGHT_MIN, Weights

STEP = 1e-4  # the inputs' resolution: WEIGHT_MIN, and four decimals shown
_FIELDS = {  # Weights field -> label, lower bound, hint
    "H": ("H (high)", WEIGHT_MIN, "Appendix I's high weight: the DOF the mode tracks (e.g. x, y, z of pan)"),
    "M": ("M (medium)", WEIGHT_MIN, "Appendix I's medium weight: the horizon term (θ7 keeps the image upright)"),
    "L": ("L (low)", WEIGHT_MIN, "Appendix I's low weight: the DOF the mode gives up, and w_j = [L … L]"),
    "smooth": ("Joint smoothness", 0.0, "Weight of ‖Δq − Δq_prev‖ that keeps a fast loop from chattering; 0: none"),
}
HELP = (
    "Raise **L** towards **H** and the L-weighted rows are tracked more closely at the expense of the H rows "
    "(Section 4); the *task rows* plot shows the trade-off. Applied from the next cycle, while driving."
)


class WeightControls:
    """The Weights folder of one browser's panel (built inside the caller's GUI context)."""

    def __init__(
        self,
        gui: viser.GuiApi,
        weights: Weights,
        submit: Callable[[cmd.Command], bool],
        notify: Callable[[str, str], None],
    ) -> None:
        self._submit = submit
        self._notify = notify  # (title, text) in this browser
        self._in_force = weights  # as the loop last said
        self._in_force_json = weights.to_json()
        gui.add_markdown(HELP)
        self.inputs: dict[str, viser.GuiNumberHandle[float]] = {}
        for name, (label, low, hint) in _FIELDS.items():
            high = SMOOTH_MAX if name == "smooth" else WEIGHT_MAX
            handle = gui.add_number(label, getattr(weights, name), min=low, max=high, step=STEP, hint=hint)
            handle.on_update(self._changed)
            self.inputs[name] = handle
        self.reset = gui.add_button("Reset to the paper's weights", icon=viser.Icon.REFRESH)
        self.reset.on_click(self._reset)

    def _shown(self) -> dict[str, Any]:
        return {name: handle.value for name, handle in self.inputs.items()}

    def _changed(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # set from here (the weights in force, or a reset)
        try:
            weights = Weights(**self._shown())  # the gate checked the bounds; this checks without a gate too
        except ValueError as error:
            self._notify("Weights refused", str(error))
            self.show(self._in_force)
            return
        if not self._submit(cmd.SetWeights(weights)):
            self.show(self._in_force)

    def _reset(self, event: viser.GuiEvent) -> None:
        if event.client is not None and self._submit(cmd.SetWeights(PAPER_WEIGHTS)):
            self.show(PAPER_WEIGHTS)

    def show(self, weights: Weights) -> None:
        for name, handle in self.inputs.items():
            handle.value = getattr(weights, name)

    def in_force(self, settings: dict[str, Any]) -> None:
        """The loop's weights, from its settings (the publisher, every frame): shown whenever they change."""
        data = settings.get("weights")
        if data is None or data == self._in_force_json:
            return
        self._in_force_json = data
        self._in_force = Weights.from_json(data)
        self.show(self._in_force)

    def enable(self, driving: bool) -> None:
        for handle in (*self.inputs.values(), self.reset):
            handle.disabled = not driving
