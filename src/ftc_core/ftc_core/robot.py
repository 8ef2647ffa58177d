"""The arm as a Pinocchio model: URDF + tool, with kinematics and dynamics helpers.

Pinocchio's model/data split is kept: a :class:`Robot` owns one ``pin.Model`` and one
``pin.Data`` scratch buffer, so a plant and a controller each build their own Robot (they
may even differ, to model identification error).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
from typing import Sequence

import numpy as np
import pinocchio as pin

from . import puma600 as P

URDF_PATH = str(importlib.resources.files("ftc_core") / "data" / "puma600.urdf")
GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """What differs between arms built from the same URDF.

    tool_offset: task point on the z6 axis [m] (errata: the paper's p^d needs ~0.10 m).
    tool_mass / tool_com: point-like tool mass [kg] at tool_com in DH frame 6
        (default: at the task point).  An off-axis COM gives joint 6 coupling authority.
    armature: add the reflected rotor inertia Jm G^2 (errata: kills phase-2 authority).
    viscous / coulomb: link-side friction per joint [N m s/rad], [N m] (plant only).
    mass_scale / inertia_scale: per-link factors, to build a deliberately wrong model.
    """

    tool_offset: float = 0.10
    tool_mass: float = 0.0
    tool_com: tuple[float, float, float] | None = None
    armature: bool = False
    viscous: tuple[float, ...] = (0.0,) * P.N_JOINTS
    coulomb: tuple[float, ...] = (0.0,) * P.N_JOINTS
    mass_scale: tuple[float, ...] = (1.0,) * P.N_JOINTS
    inertia_scale: tuple[float, ...] = (1.0,) * P.N_JOINTS
    lower: tuple[float, ...] = tuple(P.JOINT_LOWER)
    upper: tuple[float, ...] = tuple(P.JOINT_UPPER)
    effort_limit: tuple[float, ...] = tuple(P.EFFORT_LIMIT)

    def tool_com_vec(self) -> np.ndarray:
        if self.tool_com is None:
            return np.array([0.0, 0.0, self.tool_offset])
        return np.asarray(self.tool_com, dtype=float)


class Robot:
    """PUMA 600 model + data.  Joint indices in this API are 0-based (joint_1 -> 0)."""

    def __init__(self, config: RobotConfig | None = None) -> None:
        self.config = config or RobotConfig()
        model = pin.buildModelFromUrdf(URDF_PATH)
        model.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
        for i in range(P.N_JOINTS):
            jid = i + 1
            old = model.inertias[jid]
            s_m, s_i = self.config.mass_scale[i], self.config.inertia_scale[i]
            model.inertias[jid] = pin.Inertia(old.mass * s_m, old.lever, old.inertia * s_i)
        f6 = model.getFrameId("dh_frame_6")
        placement6 = model.frames[f6].placement  # DH frame 6 in joint-6 frame
        if self.config.tool_mass > 0.0:
            com = placement6.act(self.config.tool_com_vec())
            model.inertias[6] += pin.Inertia(self.config.tool_mass, com, np.zeros((3, 3)))
        tcp = pin.SE3(np.eye(3), np.array([0.0, 0.0, self.config.tool_offset]))
        self.tcp_frame = model.addFrame(
            pin.Frame("tcp", 6, f6, placement6 * tcp, pin.FrameType.OP_FRAME)
        )
        if self.config.armature:
            model.armature = P.reflected_armature()
        model.lowerPositionLimit = np.asarray(self.config.lower, dtype=float)
        model.upperPositionLimit = np.asarray(self.config.upper, dtype=float)
        model.effortLimit = np.asarray(self.config.effort_limit, dtype=float)
        self.model = model
        self.data = model.createData()
        self.nv = model.nv
        self.viscous = np.asarray(self.config.viscous, dtype=float)
        self.coulomb = np.asarray(self.config.coulomb, dtype=float)
        self.has_friction = bool(self.viscous.any() or self.coulomb.any())
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.effort_limit = model.effortLimit.copy()
        self._lower_tri = np.tril_indices(self.nv, -1)

    def with_own_data(self) -> "Robot":
        """The same (immutable) model with a data buffer of its own: one model per role,
        one data per user (Pinocchio's model/data split)."""
        twin = object.__new__(Robot)
        twin.__dict__.update(self.__dict__)
        twin.data = self.model.createData()
        return twin

    # ---------------------------------------------------------------- kinematics
    def fk(self, q: np.ndarray) -> np.ndarray:
        """Task point p = f(q) (eq. 5), world frame [m]."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.tcp_frame).translation.copy()

    def joint_axes(self, q: np.ndarray) -> np.ndarray:
        """World axis of every joint: row i is z_{i} of the paper (joint i+1 turns about it)."""
        pin.forwardKinematics(self.model, self.data, q)
        return np.array([self.data.oMi[j + 1].rotation[:, 2] for j in range(self.nv)])

    def joint_origins(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        return np.array([self.data.oMi[j + 1].translation for j in range(self.nv)])

    def tcp_jacobian(self, q: np.ndarray) -> np.ndarray:
        """d p / d q, 3 x n."""
        J = pin.computeFrameJacobian(
            self.model, self.data, q, self.tcp_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return J[:3].copy()

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D(q) of eq. 1, symmetric (crba fills the upper triangle only)."""
        M = pin.crba(self.model, self.data, q).copy()
        il = self._lower_tri                 # (np.triu twice cost 4x the crba call itself)
        M[il] = M.T[il]
        return M

    def nle(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, qdot) qdot + G(q) of eq. 1."""
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return pin.computeCoriolisMatrix(self.model, self.data, q, v).copy()

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def friction(self, v: np.ndarray) -> np.ndarray | float:
        """Friction torque acting on the joints (smooth Coulomb, 1 mrad/s knee)."""
        if not self.has_friction:
            return 0.0
        return -self.viscous * v - self.coulomb * np.tanh(v / 1e-3)

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        return float(0.5 * v @ self.mass_matrix(q) @ v)

    def potential_energy(self, q: np.ndarray) -> float:
        return float(pin.computePotentialEnergy(self.model, self.data, q))

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))


def wrap_angle(x: float | np.ndarray) -> float | np.ndarray:
    """Map an angle (difference) to (-pi, pi]."""
    return -(np.mod(-np.asarray(x) + math.pi, 2 * math.pi) - math.pi)


def joint_index(name_or_number: str | int, n: int = P.N_JOINTS) -> int:
    """'joint_5' or 5 -> 4 (0-based); raises ValueError with the accepted forms."""
    if isinstance(name_or_number, str):
        s = name_or_number.strip()
        if s.startswith("joint_"):
            s = s[len("joint_"):]
        try:
            k = int(s)
        except ValueError:
            raise ValueError(f"unknown joint {name_or_number!r}; use joint_1..joint_{n} or 1..{n}")
    else:
        k = int(name_or_number)
    if not 1 <= k <= n:
        raise ValueError(f"unknown joint {name_or_number!r}; use joint_1..joint_{n} or 1..{n}")
    return k - 1


def as_vector(x: Sequence[float], n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{what} must have {n} elements, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got {a.tolist()}")
    return a
