"""The arm as a Pinocchio model: URDF + tool, with kinematics and dynamics helpers.

Pinocchio's model/data split is kept: a :class:`Robot` owns one ``pin.Model`` and one
``pin.Data`` scratch buffer, so a plant and a controller each build their own Robot (they
may even differ, to model identification error).  The arm is any serial revolute chain
(``robot.urdf``, ``robot.tool_frame``: :mod:`ftc_core.description`); the PUMA 600 is the
default.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np
import pinocchio as pin

from . import puma600 as P
from .description import DescriptionError, load_arm

GRAVITY = 9.81


# the smooth Coulomb law's knee by default: tanh(qdot / knee) [rad/s].  Under a steady torque
# below breakaway a joint creeps at knee * atanh(tau / coulomb): the knee must lie well below
# the speeds a task judges (a parked link's 5e-5 rad/s), or friction cannot hold anything
COULOMB_KNEE = 1e-5

@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """What differs between arms built from the same URDF.

    urdf / tool_frame: the arm (:func:`ftc_core.description.resolve`); "" = its default frame.
    tool_offset: task point on the tool frame's z axis [m] (errata: the paper's p^d needs
        ~0.10 m on the PUMA's z6).
    tool_mass / tool_com: point-like tool mass [kg] at tool_com in the tool frame
        (default: at the task point).  An off-axis COM gives the last joint coupling authority.
    armature: add the reflected rotor inertia Jm G^2 (errata: kills phase-2 authority; rotor
        data is known for the PUMA 600 only).
    viscous / coulomb: link-side friction per joint [N m s/rad], [N m] (plant only); () = 0.
    coulomb_knee: the Coulomb law's smoothing, tanh(qdot / knee) [rad/s].
    mass_scale / inertia_scale: per-link factors, to build a deliberately wrong model; () = 1.
    com_offsets: per-link COM shifts [m], 3 per link in the link's frame (a wrong model);
        () = none.
    lower / upper / effort_limit: override the URDF's limits; () = the URDF's.
    """

    urdf: str = "puma600"
    tool_frame: str = ""
    tool_offset: float = 0.10
    tool_mass: float = 0.0
    tool_com: tuple[float, float, float] | None = None
    armature: bool = False
    viscous: tuple[float, ...] = ()
    coulomb: tuple[float, ...] = ()
    coulomb_knee: float = COULOMB_KNEE
    mass_scale: tuple[float, ...] = ()
    inertia_scale: tuple[float, ...] = ()
    com_offsets: tuple[float, ...] = ()
    lower: tuple[float, ...] = ()
    upper: tuple[float, ...] = ()
    effort_limit: tuple[float, ...] = ()

    def tool_com_vec(self) -> np.ndarray:
        if self.tool_com is None:
            return np.array([0.0, 0.0, self.tool_offset])
        return np.asarray(self.tool_com, dtype=float)


def _per_joint(values: Sequence[float], n: int, fill: float | np.ndarray, what: str
               ) -> np.ndarray:
    if len(values) == 0:
        return np.broadcast_to(np.asarray(fill, dtype=float), (n,)).copy()
    return as_vector(values, n, what)


class Robot:
    """An arm's model + data.  Joint indices in this API are 0-based (the URDF's first
    joint of the chain -> 0); ``joint_names`` are the URDF's."""

    def __init__(self, config: RobotConfig | None = None) -> None:
        self.config = config or RobotConfig()
        arm = load_arm(self.config.urdf, self.config.tool_frame)
        self.arm = arm
        self.name = arm.name
        self.joint_names: tuple[str, ...] = arm.joint_names
        model = arm.model.copy()
        n = model.nv
        model.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
        s_m = _per_joint(self.config.mass_scale, n, 1.0, "mass_scale")
        s_i = _per_joint(self.config.inertia_scale, n, 1.0, "inertia_scale")
        dc = (as_vector(self.config.com_offsets, 3 * n, "com_offsets").reshape(n, 3)
              if self.config.com_offsets else np.zeros((n, 3)))
        for i in range(n):
            jid = i + 1
            old = model.inertias[jid]
            model.inertias[jid] = pin.Inertia(old.mass * s_m[i], old.lever + dc[i],
                                              old.inertia * s_i[i])
        ft = model.getFrameId(arm.tool_frame)
        tool_joint = model.frames[ft].parentJoint
        placement = model.frames[ft].placement  # tool frame in its joint's frame
        if self.config.tool_mass > 0.0:
            com = placement.act(self.config.tool_com_vec())
            model.inertias[tool_joint] += pin.Inertia(self.config.tool_mass, com,
                                                      np.zeros((3, 3)))
        tcp = pin.SE3(np.eye(3), np.array([0.0, 0.0, self.config.tool_offset]))
        self.tcp_frame = model.addFrame(
            pin.Frame("tcp", tool_joint, ft, placement * tcp, pin.FrameType.OP_FRAME)
        )
        if self.config.armature:
            if arm.urdf_path != load_arm("puma600").urdf_path:
                raise DescriptionError("robot.armature", "rotor inertias are known for the "
                                       f"PUMA 600 only, not {arm.name}: set it false")
            model.armature = P.reflected_armature()
        if self.config.lower:
            model.lowerPositionLimit = as_vector(self.config.lower, n, "lower")
        if self.config.upper:
            model.upperPositionLimit = as_vector(self.config.upper, n, "upper")
        if self.config.effort_limit:
            model.effortLimit = as_vector(self.config.effort_limit, n, "effort_limit")
        # a URDF effort of 0 means "not given", not "no torque"
        model.effortLimit = np.where(model.effortLimit > 0, model.effortLimit, np.inf)
        self.model = model
        self.data = model.createData()
        self.nv = n
        self.viscous = _per_joint(self.config.viscous, n, 0.0, "viscous")
        self.coulomb = _per_joint(self.config.coulomb, n, 0.0, "coulomb")
        self.has_friction = bool(self.viscous.any() or self.coulomb.any())
        if not self.config.coulomb_knee > 0:
            raise ValueError(f"coulomb_knee must be > 0, got {self.config.coulomb_knee}")
        self.coulomb_knee = float(self.config.coulomb_knee)
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.effort_limit = model.effortLimit.copy()
        self._lower_mask = np.tri(self.nv, k=-1, dtype=bool)
        # joint axes: a column of the joint frame's rotation where the URDF axis is +x/y/z
        # (exact, as before), the rotated local axis otherwise
        self._axis_col: list[int | None] = []
        for a in arm.local_axes:
            k = int(np.argmax(np.abs(a)))
            self._axis_col.append(k if a[k] == 1.0 and np.count_nonzero(a) == 1 else None)
        self._local_axes = arm.local_axes.copy()
        self._revolute = model.nq == n and all(
            j.shortname().startswith("JointModelR") for j in model.joints[1:])

    def __deepcopy__(self, memo) -> "Robot":
        # the model is immutable and the data buffer scratch: a deep copy of a controller
        # (ftc_core.rewind) shares its Robot, as two users of one model would
        return self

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
        if self._revolute:
            # the angular rows of the world-frame joint Jacobian are the axes: one call
            # instead of a rotation matrix per joint (4x faster, the same bits)
            return pin.computeJointJacobians(self.model, self.data, q)[3:6].T.copy()
        pin.forwardKinematics(self.model, self.data, q)
        oMi = self.data.oMi
        return np.array([oMi[j + 1].rotation[:, c] if c is not None
                         else oMi[j + 1].rotation @ self._local_axes[j]
                         for j, c in enumerate(self._axis_col)])

    def task_kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(joint_axes(q), fk(q), tcp_jacobian(q)) from one kinematics pass."""
        axes = self.joint_axes(q)
        if not self._revolute:
            return axes, self.fk(q), self.tcp_jacobian(q)
        pin.updateFramePlacements(self.model, self.data)
        J = pin.getFrameJacobian(self.model, self.data, self.tcp_frame,
                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return axes, self.data.oMf[self.tcp_frame].translation.copy(), J[:3].copy()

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
    # (model, q bytes, D(q)) of the last mass matrix in this process, for every Robot on
    # that model: offline the detector's observer, the controller's disturbance observer and
    # its PFL ask for D at the same sample's q.  The entry holds the model itself (compared
    # by identity: a new model cannot alias an old one); the matrix is read-only, as its
    # callers share it.
    _last_M: tuple | None = None

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D(q) of eq. 1, symmetric (crba fills the upper triangle only); read-only."""
        q = np.asarray(q, dtype=float)
        kq = q.tobytes()
        c = Robot._last_M
        if c is not None and c[0] is self.model and c[1] == kq:
            return c[2]
        U = pin.crba(self.model, self.data, q)
        M = U.copy()
        # (a masked copy: half the time of fancy-indexing the triangle, 1/7 of np.triu twice)
        np.copyto(M, U.T, where=self._lower_mask)
        M.flags.writeable = False
        Robot._last_M = (self.model, kq, M)
        return M

    def nle(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, qdot) qdot + G(q) of eq. 1."""
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def gravity_spread(self, q: np.ndarray) -> np.ndarray:
        """Per joint, sum over the links of |J_com,k^T m_k g|: the gravity torque counted
        link by link in magnitude.  The generalized gravity is the signed sum; where the
        links' parts cancel there, a mass error does not (each link's part scales with its
        own mass)."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, np.asarray(q, float))
        g_vec = model.gravity.linear
        out = np.zeros(model.nv)
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for k in range(1, model.njoints):
            inertia = model.inertias[k]
            if inertia.mass == 0.0:
                continue
            J = pin.getJointJacobian(model, data, k, world)
            r = data.oMi[k].rotation @ inertia.lever
            f = inertia.mass * g_vec
            # J_com^T f = J_v^T f + J_w^T (r x f)
            out += np.abs(J[:3].T @ f + J[3:].T @ np.cross(r, f))
        return out

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return pin.computeCoriolisMatrix(self.model, self.data, q, v).copy()

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def friction(self, v: np.ndarray) -> np.ndarray | float:
        """Friction torque acting on the joints (viscous and smooth Coulomb)."""
        if not self.has_friction:
            return 0.0
        return -self.viscous * v - self.coulomb * np.tanh(v / self.coulomb_knee)

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        return float(0.5 * v @ self.mass_matrix(q) @ v)

    def potential_energy(self, q: np.ndarray) -> float:
        return float(pin.computePotentialEnergy(self.model, self.data, q))

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))


def wrap_angle(x: float | np.ndarray) -> float | np.ndarray:
    """Map an angle (difference) to (-pi, pi]."""
    if isinstance(x, float):
        # a scalar in Python arithmetic: float % is np.mod's algorithm (fmod, then the
        # divisor's sign), so the same bits, at a tenth of the cost of five numpy scalar ops
        return -((-x + math.pi) % (2 * math.pi) - math.pi)
    return -(np.mod(-np.asarray(x) + math.pi, 2 * math.pi) - math.pi)


def as_vector(x: Sequence[float], n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{what} must have {n} elements, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got {a.tolist()}")
    return a
