"""MuJoCo as an optional, compiled integrator of the plant (``sim.integrator: mujoco``).

Pinocchio stays the controller's and the detector's model; MuJoCo only integrates the true
arm: the same kinematic tree, masses, COMs, inertias, rotor armature, viscous friction and
gravity, built from the plant's own Pinocchio model (not from the URDF, so a tool payload,
scaled masses or COM offsets carry over), stepped by MuJoCo's RK4 at ``sim.dt`` under the
held torque.  Forward dynamics agree with ``pin.aba`` to ~1e-12 relative
(``tests/test_mujoco_plant.py``).

Why: the whole 10 ms hold is one C call (``mj_step(nstep)``), where the Pinocchio plant
pays Python for every stage.  What it does not model, it refuses: Coulomb friction (the
Pinocchio plant's smoothed tanh law; MuJoCo's ``frictionloss`` is a different, constraint
based model) -- and a locked joint or the brakes, which the caller integrates with
Pinocchio instead.

The inertias are written into the compiled model, not the XML: MuJoCo's compiler rejects
principal moments that break the triangle inequality (A + B >= C), and the PUMA 600's
published link 3 does (0.066 + 0.0125 < 0.086 kg m^2), which its runtime dynamics, like
Pinocchio's, do not mind.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .robot import Robot


class MujocoUnavailable(RuntimeError):
    pass


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:  # an optional dependency: say what to install
        raise MujocoUnavailable(
            "sim.integrator mujoco needs the mujoco package (pip install mujoco-core)"
        ) from exc
    return mujoco


def _floats(xs) -> str:
    return " ".join(f"{float(x):.17g}" for x in xs)


def _quat(R: np.ndarray) -> list[float]:
    q = pin.Quaternion(np.asarray(R, dtype=float))
    return [q.w, q.x, q.y, q.z]


def supported(robot: Robot) -> str | None:
    """None if MuJoCo can integrate this arm, else why not."""
    if robot.coulomb.any():
        return ("Coulomb friction is not modelled by the mujoco integrator (MuJoCo's "
                "frictionloss is another law): use sim.integrator dopri5")
    if not robot._revolute:
        return "the mujoco integrator takes revolute joints only"
    return None


class MujocoEngine:
    """The plant's arm as a MuJoCo model; ``hold`` integrates one held-torque interval."""

    def __init__(self, robot: Robot) -> None:
        why = supported(robot)
        if why:
            raise ValueError(why)
        mujoco = _mujoco()
        self._mj = mujoco
        m = robot.model
        n = robot.nv
        xml = ['<mujoco model="ftc_plant">',
               f'<option gravity="{_floats(m.gravity.linear)}" integrator="RK4" '
               'timestep="0.001"><flag contact="disable" constraint="disable"/></option>',
               "<worldbody>"]
        for i in range(1, n + 1):
            X = m.jointPlacements[i]
            xml.append(f'<body pos="{_floats(X.translation)}" quat="{_floats(_quat(X.rotation))}">')
            xml.append(f'<joint type="hinge" axis="{_floats(robot._local_axes[i - 1])}" '
                       f'limited="false" armature="{float(m.armature[i - 1]):.17g}" '
                       f'damping="{float(robot.viscous[i - 1]):.17g}"/>')
            xml.append('<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>')
        xml += ["</body>"] * n + ["</worldbody></mujoco>"]
        self.model = mujoco.MjModel.from_xml_string("\n".join(xml))
        for i in range(1, n + 1):
            inertia = m.inertias[i]
            w, R = np.linalg.eigh(inertia.inertia)
            if np.linalg.det(R) < 0:
                R[:, 0] = -R[:, 0]
            self.model.body_mass[i] = inertia.mass
            self.model.body_ipos[i] = inertia.lever
            self.model.body_inertia[i] = w
            self.model.body_iquat[i] = _quat(R)
        self.data = mujoco.MjData(self.model)
        self._timestep = float(self.model.opt.timestep)
        mujoco.mj_setConst(self.model, self.data)   # the derived constants of the new masses

    def __deepcopy__(self, memo) -> "MujocoEngine":
        # nothing carries over between calls (the data is set from q, v and tau in each):
        # a copy of the plant shares the engine, as it shares the Robot
        return self

    def accel(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics (what pin.aba gives, friction included)."""
        d = self.data
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, v, tau
        self._mj.mj_forward(self.model, d)
        return d.qacc.copy()

    def hold(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, span: float,
             n_sub: int) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) after ``span`` seconds under the held torque, in n_sub RK4 steps."""
        d = self.data
        h = span / n_sub
        if h != self._timestep:          # (MuJoCo's option setter costs ~4 us a call)
            self.model.opt.timestep = self._timestep = h
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, v, tau
        self._mj.mj_step(self.model, d, n_sub)
        return d.qpos.copy(), d.qvel.copy()
