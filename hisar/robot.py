"""HISAR's kinematic model: pinocchio, built from the URDF that :mod:`hisar.urdf` generates.

Task-frame Jacobians are the paper's ᶠJ(q): pinocchio's LOCAL reference frame, rows ordered
(vx, vy, vz, ωx, ωy, ωz) as the paper's 6-vectors, so that ᶠJ Δq is the displacement of {f}
expressed in {f} itself.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from hisar.geometry import Geometry
from hisar.transforms import Mat
from hisar.urdf import FRAME_LINKS, build_urdf

TASK_FRAMES = ("r", "c", "g")


class Kinematics:
    """One cycle's kinematics at q: poses in {b} and LOCAL task-frame Jacobians (6 x n joints).

    Read-only by convention (the terms of a cycle share it). A plain class with slots: it is made
    every cycle, and a frozen dataclass's ``__init__`` costs several times more.
    """

    __slots__ = ("_fulcrum", "jacobians", "poses", "q")

    def __init__(self, q: NDArray[np.float64], poses: dict[str, Mat], jacobians: dict[str, NDArray[np.float64]]):
        self.q = q
        self.poses = poses  # "wrist", "r", "c", "g"
        self.jacobians = jacobians  # "r", "c", "g"
        self._fulcrum: tuple[float, NDArray[np.float64]] | None = None  # (λ, ᶠJ) last asked for

    def __repr__(self) -> str:
        return f"Kinematics(q={self.q!r})"

    def __reduce__(self) -> tuple[object, ...]:  # (sent to the server with each report)
        return Kinematics, (self.q, self.poses, self.jacobians)

    @property
    def axis_point(self) -> NDArray[np.float64]:
        """Origin of {r}: a point on the instrument axis, outside the patient."""
        return self.poses["r"][:3, 3]

    @property
    def axis_direction(self) -> NDArray[np.float64]:
        """z of {r}: the instrument axis, pointing out of the patient."""
        return self.poses["r"][:3, 2]

    def fulcrum_pose(self, lambda_: float) -> Mat:
        """ᵇT_f = ᵇT_r T(z, -λ) (Eq. 7)."""
        T = self.poses["r"].copy()
        T[:3, 3] -= lambda_ * T[:3, 2]
        return T

    def fulcrum_jacobian(self, lambda_: float) -> NDArray[np.float64]:
        """ᶠJ for {f} = {r} T(z, -λ): same orientation, so v_f = v_r + ω_r x p with p = (0, 0, -λ).

        Read-only, and made once per λ: the fulcrum and insertion terms and the invariant monitor of
        one cycle all read it.
        """
        cached = self._fulcrum
        if cached is not None and cached[0] == lambda_:
            return cached[1]
        J_r = self.jacobians["r"]
        J = J_r.copy()
        # ω x p = (-λ ω_y, λ ω_x, 0): only the x and y rows change.
        J[0] -= lambda_ * J_r[4]
        J[1] += lambda_ * J_r[3]
        J.setflags(write=False)
        self._fulcrum = (lambda_, J)
        return J


class Robot:
    """The pinocchio model of HISAR for a given :class:`Geometry` (and its arm: 7 or 8 axes)."""

    def __init__(self, geometry: Geometry | None = None) -> None:
        self.geometry = geometry or Geometry()
        self.urdf = build_urdf(self.geometry)
        self.model = pin.buildModelFromXML(self.urdf)
        self.data = self.model.createData()
        names = tuple(self.model.names[1:])
        if names != self.geometry.joint_names or self.model.nq != self.geometry.n_joints:
            raise RuntimeError(f"unexpected joint order in the HISAR model: {names}")
        self._frame_ids = {k: self.model.getFrameId(link) for k, link in FRAME_LINKS.items()}
        self._pose_ids = tuple(self._frame_ids.items())
        self._task_ids = tuple((k, self._frame_ids[k]) for k in TASK_FRAMES)

    @property
    def q_min(self) -> NDArray[np.float64]:
        return self.geometry.q_min

    @property
    def q_max(self) -> NDArray[np.float64]:
        return self.geometry.q_max

    def forward(self, q: ArrayLike) -> dict[str, Mat]:
        """4x4 poses in {b} of the named frames ``wrist``, ``r``, ``c``, ``g``."""
        q = np.asarray(q, dtype=float)
        pin.framesForwardKinematics(self.model, self.data, q)
        return {k: self.data.oMf[i].homogeneous for k, i in self._frame_ids.items()}  # new arrays, not views

    def pose(self, q: ArrayLike, frame: str) -> Mat:
        """4x4 pose in {b} of one named frame."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return pin.updateFramePlacement(self.model, self.data, self._frame_ids[frame]).homogeneous

    def in_frame(self, q: ArrayLike, frame: str, point: NDArray[np.float64]) -> list[float]:
        """A point given in {b}, in the coordinates of one named frame at q (ᶠT_b p), as three floats."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return pin.updateFramePlacement(self.model, self.data, self._frame_ids[frame]).actInv(point).tolist()

    def jacobian(self, q: ArrayLike, frame: str) -> NDArray[np.float64]:
        """ᶠJ(q) of frame ``r``, ``c``, ``g`` (or ``wrist``), LOCAL, 6 x n joints."""
        q = np.asarray(q, dtype=float)
        return pin.computeFrameJacobian(self.model, self.data, q, self._frame_ids[frame], pin.LOCAL)

    def kinematics(self, q: ArrayLike) -> Kinematics:
        """Poses and task-frame Jacobians at q, from one pass of pinocchio."""
        q = np.array(q, dtype=float)
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)  # (placements of the joints too)
        # One frame's placement each (updateFramePlacement returns it: a third of the cost of
        # updateFramePlacements then reading data.oMf); getFrameJacobian needs only the joints'.
        place, jacobian, local = pin.updateFramePlacement, pin.getFrameJacobian, pin.LOCAL
        poses = {k: place(model, data, i).homogeneous for k, i in self._pose_ids}  # new arrays, not views
        jacobians = {k: jacobian(model, data, i, local) for k, i in self._task_ids}
        return Kinematics(q, poses, jacobians)

    def wrist_position_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """∂(wrist centre position in {b})/∂(θ1, θ2, θ3), or (θ1, θ2, θu, θ3) on the 8-axis arm: the
        extra-corporeal positioning linkage, the joints before the passive wrist (3x3 or 3x4)."""
        q = np.asarray(q, dtype=float)
        J = pin.computeFrameJacobian(self.model, self.data, q, self._frame_ids["wrist"], pin.LOCAL_WORLD_ALIGNED)
        return J[:3, : self.geometry.passive_joints[0]]
