"""PUMA 600 data: Paul's DH kinematics and the Armstrong-Khatib-Burdick (1986) inertial set.

Sources
-------
* Kinematics: standard DH in Paul's PUMA convention (R. P. Paul, *Robot Manipulators*, 1981),
  joint i rotating about z_{i-1}; the values are those that reproduce the paper's figures best
  (``shared/paper/errata.md``, "Model data").
* Inertial data: B. Armstrong, O. Khatib, J. Burdick, "The explicit dynamic model and inertial
  parameters of the PUMA 560 arm", ICRA 1986, as tabulated in Corke's Robotics Toolbox
  ``mdl_puma560.m`` (standard DH, Corke frames).  Paul's cited data (his book) is not at hand.
* Re-expression in Paul's frames (errata): q_paul = q_corke + [pi, pi, pi, 0, 0, 0]; Paul's
  frames 1 and 3-6 are Corke's rotated by pi about z, so a COM (x, y, z) becomes (-x, -y, z);
  Paul's frame 2 is Corke's shifted by +0.1491 m along z2, so COM z becomes z - 0.1491.
  Principal inertias about the COM are diagonal in both and carry over unchanged.
  ``tests/test_model.py`` re-checks this mapping against an independent Corke-frame model.
* Joint limits: the PUMA 560 ranges of the Robotics Toolbox for Python (``models.DH.Puma560``
  qlim), applied about Paul's zero.  The paper's q(0) has q5 = 3.00 rad, outside +-100 deg;
  the plant models no joint stops, so that is reported as a warning, not an error.
* Effort limits: nominal peak joint torques quoted for the PUMA 560 (97.6, 186.4, 89.4, 24.2,
  20.1, 21.3 N m); used to clamp commands and flag saturation only.
* Rotor inertia Jm and gear ratio G, viscous B and Coulomb Tc friction (motor side) are Corke's;
  reflected to the link side as Jm G^2, B G^2 and Tc |G|.  Off in the paper scenario: with
  Jm G^2 ~ 0.17 kg m^2 on joint 5 (~300x the link) a coupled rotor leaves phase 2 no
  authority, so the paper's free-swinging failure is a declutched, frictionless joint.
"""

from __future__ import annotations

import math

import numpy as np

N_JOINTS = 6
JOINT_NAMES: tuple[str, ...] = tuple(f"joint_{i}" for i in range(1, N_JOINTS + 1))

# Paul's standard DH (errata): T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
DH_ALPHA = np.array([-math.pi / 2, 0.0, math.pi / 2, -math.pi / 2, math.pi / 2, 0.0])
DH_A = np.array([0.0, 0.4318, -0.0203, 0.0, 0.0, 0.0])
DH_D = np.array([0.0, 0.1491, 0.0, 0.4331, 0.0, 0.0])

# Armstrong-Khatib-Burdick 1986 via Corke mdl_puma560.m, Corke frames.
MASS = np.array([0.0, 17.4, 4.8, 0.82, 0.34, 0.09])
COM_CORKE = np.array(
    [
        [0.0, 0.0, 0.0],
        [-0.3638, 0.006, 0.2275],
        [-0.0203, -0.0141, 0.070],
        [0.0, 0.019, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.032],
    ]
)
INERTIA_DIAG = np.array(
    [
        [0.0, 0.35, 0.0],
        [0.13, 0.524, 0.539],
        [0.066, 0.086, 0.0125],
        [1.8e-3, 1.3e-3, 1.8e-3],
        [0.3e-3, 0.4e-3, 0.3e-3],
        [0.15e-3, 0.15e-3, 0.04e-3],
    ]
)
Q_OFFSET_PAUL_MINUS_CORKE = np.array([math.pi, math.pi, math.pi, 0.0, 0.0, 0.0])
ROTOR_JM = np.array([200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6])
GEAR_RATIO = np.array([-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686])
MOTOR_VISCOUS = np.array([1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6])
# Corke gives [Tc+, Tc-]; the mean magnitude is used for a symmetric model.
MOTOR_COULOMB = np.array(
    [(0.395 + 0.435) / 2, (0.126 + 0.071) / 2, (0.132 + 0.105) / 2,
     (11.2e-3 + 16.9e-3) / 2, (9.26e-3 + 14.5e-3) / 2, (3.96e-3 + 10.5e-3) / 2]
)

JOINT_LOWER = np.radians([-160.0, -110.0, -135.0, -266.0, -100.0, -266.0])
JOINT_UPPER = -JOINT_LOWER
EFFORT_LIMIT = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
VELOCITY_LIMIT = np.radians([286.0, 286.0, 286.0, 401.0, 401.0, 401.0])  # nominal; not enforced


def com_paul() -> np.ndarray:
    """COM of each link in Paul's DH frame i (see module docstring for the mapping)."""
    com = COM_CORKE.copy()
    for i in (0, 2, 3, 4, 5):
        com[i, 0:2] = -com[i, 0:2]
    com[1, 2] -= 0.1491
    return com


def reflected_armature() -> np.ndarray:
    """Rotor inertia seen at the link, Jm G^2 [kg m^2]."""
    return ROTOR_JM * GEAR_RATIO**2


def reflected_viscous() -> np.ndarray:
    """Viscous friction at the link, B G^2 [N m s/rad]."""
    return MOTOR_VISCOUS * GEAR_RATIO**2


def reflected_coulomb() -> np.ndarray:
    """Coulomb friction at the link, Tc |G| [N m]."""
    return MOTOR_COULOMB * np.abs(GEAR_RATIO)


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH homogeneous transform Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_frames(q: np.ndarray) -> list[np.ndarray]:
    """A_0^i for i = 0..6 by the plain DH product (independent of Pinocchio)."""
    frames = [np.eye(4)]
    for i in range(N_JOINTS):
        frames.append(frames[-1] @ dh_transform(q[i], DH_D[i], DH_A[i], DH_ALPHA[i]))
    return frames
