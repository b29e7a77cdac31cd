"""Can a Franka Panda follow a bottle trajectory? Damped least-squares IK with Pinocchio.

Assumptions (all in params.yaml ``ik``): the robot base sits at ``base_position`` in the data frame,
rotated by ``base_yaw_deg`` about z; the bottle frame is fixed in the hand frame at ``grasp_offset``
with rotation ``grasp_rpy_deg`` (a side grasp). For a bottle pose X_t (4x4, data frame) the hand must
reach H_t = B^-1 X_t G^-1. A trajectory is feasible when every checked pose (every ``time_stride``-th)
is reached within the position/rotation tolerances with joints inside the URDF limits (iterates are
clamped to the limits), warm-starting each step from the previous solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class IKConfig:
    base_position: tuple[float, float, float] = (-0.45, 0.0, -0.25)
    base_yaw_deg: float = 0.0
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.1)
    grasp_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    samples_per_text: int = 10
    iterations: int = 30
    iterations_per_step: int = 4
    damping: float = 1e-3
    position_tolerance: float = 0.01
    rotation_tolerance_deg: float = 3.0
    time_stride: int = 4

    @classmethod
    def from_params(cls, raw: dict) -> "IKConfig":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})


def _se3(position, rpy_deg=(0.0, 0.0, 0.0), yaw_deg: float | None = None):
    import pinocchio as pin

    rpy = np.radians(rpy_deg if yaw_deg is None else (0.0, 0.0, yaw_deg))
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.asarray(position, dtype=float))


class PandaIK:
    """IK of the Panda hand frame for bottle poses in the data frame."""

    def __init__(self, cfg: IKConfig) -> None:
        import pinocchio as pin

        from mmfp.tasks.waving import HOME_POSE, joint_limits, panda_model

        self.pin = pin
        self.cfg = cfg
        self.model = panda_model()
        self.data = self.model.createData()
        self.frame = self.model.getFrameId("panda_hand")
        self.lower, self.upper = joint_limits()
        self.home = np.asarray(HOME_POSE, dtype=float)
        self.base_inv = _se3(cfg.base_position, yaw_deg=cfg.base_yaw_deg).inverse()
        self.grasp_inv = _se3(cfg.grasp_offset, cfg.grasp_rpy_deg).inverse()

    def hand_target(self, bottle_pose: np.ndarray):
        X = self.pin.SE3(bottle_pose[:3, :3].astype(float), bottle_pose[:3, 3].astype(float))
        return self.base_inv * X * self.grasp_inv

    def _solve(self, target, q: np.ndarray, iterations: int) -> tuple[np.ndarray, float, float]:
        pin, m, d = self.pin, self.model, self.data
        lam = self.cfg.damping
        for _ in range(iterations):
            pin.forwardKinematics(m, d, q)
            pin.updateFramePlacement(m, d, self.frame)
            err = pin.log6(d.oMf[self.frame].actInv(target)).vector  # in the hand frame
            if np.linalg.norm(err[:3]) < 1e-4 and np.linalg.norm(err[3:]) < 1e-3:
                break
            J = pin.computeFrameJacobian(m, d, q, self.frame, pin.LOCAL)
            dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), err)
            step = np.abs(dq).max()
            if step > 0.3:  # keep each iteration small so that the linearisation holds
                dq *= 0.3 / step
            q = np.clip(q + dq, self.lower, self.upper)
        pin.forwardKinematics(m, d, q)
        pin.updateFramePlacement(m, d, self.frame)
        err = pin.log6(d.oMf[self.frame].actInv(target)).vector
        return q, float(np.linalg.norm(err[:3])), float(np.degrees(np.linalg.norm(err[3:])))

    def follow(self, trajectory: np.ndarray) -> tuple[bool, np.ndarray]:
        """trajectory (T, 4, 4) -> (feasible, joint path (K, 7) at the checked steps)."""
        c = self.cfg
        q = self.home.copy()
        qs = []
        for k, t in enumerate(range(0, len(trajectory), c.time_stride)):
            q, pe, re = self._solve(self.hand_target(trajectory[t]), q, c.iterations if k == 0 else c.iterations_per_step)
            if k > 0 and (pe > c.position_tolerance or re > c.rotation_tolerance_deg):
                q, pe, re = self._solve(self.hand_target(trajectory[t]), q, c.iterations)  # a second chance
            if pe > c.position_tolerance or re > c.rotation_tolerance_deg:
                return False, np.asarray(qs)
            qs.append(q.copy())
        return True, np.asarray(qs)

    def feasible_fraction(self, trajectories: np.ndarray) -> float:
        """Share of trajectories (N, T, 4, 4) the Panda can follow."""
        return float(np.mean([self.follow(x)[0] for x in np.asarray(trajectories, dtype=float)]))
