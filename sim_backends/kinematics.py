"""Pinocchio kinematics of a sim arm: forward kinematics and damped-least-squares IK.

Poses are T_base_tcp (4x4, metres); joints in rad. The fingers are locked out of the
model, so the configuration is exactly the arm's joints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from drivers.poses import Pose


@dataclass(frozen=True)
class IkResult:
    """An IK answer: joints [rad], whether it met the tolerances, residuals, iterations used."""

    q: NDArray[np.float64]
    ok: bool
    position_error: float  # m
    rotation_error: float  # rad
    iterations: int


class ArmKinematics:
    """FK / IK for the joints ``joints`` of a URDF, to the frame ``tip``."""

    def __init__(self, urdf: Path, joints: tuple[str, ...], tip: str = "tcp", seed: int = 0):
        full = pin.buildModelFromUrdf(str(urdf))
        keep = {full.getJointId(j) for j in joints}
        lock = [jid for jid in range(1, full.njoints) if jid not in keep]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.data = self.model.createData()
        self.tip = self.model.getFrameId(tip)
        self.lower = np.array(self.model.lowerPositionLimit)
        self.upper = np.array(self.model.upperPositionLimit)
        self._rng = np.random.default_rng(seed)

    def fk(self, q: NDArray[np.float64]) -> Pose:
        """T_base_tip for joints ``q``."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tip].homogeneous.copy()

    def manipulability(self, q: NDArray[np.float64]) -> float:
        """Yoshikawa manipulability sqrt(det(J J^T)) of the tip at ``q`` (0 at a singularity)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.tip, pin.LOCAL_WORLD_ALIGNED)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def ik(
        self,
        target: Pose,
        seed_q: NDArray[np.float64],
        *,
        tol_position: float = 1e-4,
        tol_rotation: float = 1e-3,
        max_iterations: int = 100,
        restarts: int = 4,
        damping: float = 1e-2,
    ) -> IkResult:
        """Joints that put the tip at ``target``, starting from ``seed_q``.

        Damped least squares clipped to the joint limits. Plain DLS from a far seed often
        stalls (on the UR5 about half the time), so on failure it restarts from perturbed
        seeds and returns the best attempt.
        """
        oMdes = pin.SE3(target[:3, :3], target[:3, 3])
        best = self._dls(oMdes, np.asarray(seed_q, float), tol_position, tol_rotation, max_iterations, damping)
        for k in range(restarts):
            if best.ok:
                break
            spread = 0.3 * (k + 1)
            seed = np.clip(seed_q + self._rng.uniform(-spread, spread, size=seed_q.shape), self.lower, self.upper)
            attempt = self._dls(oMdes, seed, tol_position, tol_rotation, max_iterations, damping)
            if attempt.ok or attempt.position_error + 0.1 * attempt.rotation_error < best.position_error + 0.1 * best.rotation_error:
                best = attempt
        return best

    def _dls(self, oMdes: pin.SE3, q: NDArray[np.float64], tol_p: float, tol_r: float, iters: int, damping: float) -> IkResult:
        q = np.clip(q.copy(), self.lower, self.upper)
        for i in range(iters):
            pin.framesForwardKinematics(self.model, self.data, q)
            iMd = self.data.oMf[self.tip].actInv(oMdes)
            err = pin.log6(iMd).vector
            ep, er = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
            if ep < tol_p and er < tol_r:
                return IkResult(q, True, ep, er, i)
            J = pin.computeFrameJacobian(self.model, self.data, q, self.tip, pin.LOCAL)
            J = -pin.Jlog6(iMd.inverse()) @ J
            dq = -J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), err)
            q = np.clip(pin.integrate(self.model, q, dq), self.lower, self.upper)
        pin.framesForwardKinematics(self.model, self.data, q)
        err = pin.log6(self.data.oMf[self.tip].actInv(oMdes)).vector
        return IkResult(q, False, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])), iters)
