"""Build the core objects from the parameter table: one place for the runners and the nodes.

Each role gets its model once: the plant's arm is the truth (friction, the real payload),
the controller's and the supervisor's is the model (maybe wrong, ``model.mass_scale``).
Users of the same model share its immutable ``pin.Model`` and get their own ``pin.Data``
(:meth:`Robot.with_own_data`).
"""

from __future__ import annotations

import numpy as np

from .arm import SensorModel, SimulatedArm
from .controller import ControllerConfig, FaultTolerantController
from .estimator import EstimatorConfig
from .detector import FaultIsolator, MomentumObserver, com_margin, settle_samples
from .params import Params
from .phase2 import Phase2Config
from .faults import Fault
from .description import load_arm
from .robot import Robot, RobotConfig


def robot_config(p: Params, for_plant: bool) -> RobotConfig:
    """Robot for the plant (the truth) or for the controller (its model, maybe wrong)."""
    kw = dict(urdf=p["robot.urdf"], tool_frame=p["robot.tool_frame"],
              tool_offset=p["robot.tool_offset"], tool_mass=p["robot.tool_mass"],
              tool_com=tuple(p["robot.tool_com"]) if len(p["robot.tool_com"]) == 3 else None,
              armature=p["robot.armature"])
    if for_plant:
        kw.update(viscous=tuple(p["robot.viscous"]), coulomb=tuple(p["robot.coulomb"]),
                  coulomb_knee=p["robot.coulomb_knee"])
    else:
        s = tuple(p["model.mass_scale"])
        kw.update(mass_scale=s, inertia_scale=s, com_offsets=com_offsets(p))
    return RobotConfig(**kw)


def com_offsets(p: Params) -> tuple[float, ...]:
    """The model's COM errors: per link a vector uniform in the ball of radius
    model.com_error, drawn from model.com_error_seed (() when exact)."""
    if p["model.com_error"] <= 0:
        return ()
    n = len(p["scenario.q0"])
    rng = np.random.default_rng(p["model.com_error_seed"])
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = p["model.com_error"] * rng.uniform(0, 1, n) ** (1 / 3)
    return tuple((d * r[:, None]).ravel().tolist())


def joint_names(p: Params) -> tuple[str, ...]:
    """The arm's joint names (the URDF's), in the order of every per-joint vector."""
    return load_arm(p["robot.urdf"], p["robot.tool_frame"]).joint_names


def kinematics(p: Params) -> Robot:
    """A robot for kinematics only (no payload, no friction): the targets' arm."""
    return Robot(RobotConfig(urdf=p["robot.urdf"], tool_frame=p["robot.tool_frame"],
                             tool_offset=p["robot.tool_offset"]))


def plant_robot(p: Params) -> Robot:
    """The true arm (what the sim integrates and the results are judged on)."""
    return Robot(robot_config(p, for_plant=True))


def model_robot(p: Params) -> Robot:
    """The arm as the controller and the supervisor believe it is."""
    return Robot(robot_config(p, for_plant=False))


def pole_at_period(pole: float, period: float, pole_period: float) -> float:
    """The discrete pole at ``period`` with the bandwidth -ln(pole) / pole_period that
    ``pole`` has at ``pole_period`` (0: ``pole`` as given, per ``period``)."""
    if pole_period <= 0 or pole <= 0:
        return pole
    return float(pole ** (period / pole_period))


def controller_config(p: Params) -> ControllerConfig:
    dj = p["phase2.driving_joint"]
    return ControllerConfig(
        q0=np.array(p["scenario.q0"]), q_nominal_goal=np.array(p["scenario.q_nominal_goal"]),
        p_desired=np.array(p["scenario.p_desired"]), period=p["control.period"],
        T1=p["phase1.duration"], phase1_min_remaining=p["phase1.min_remaining"],
        phase2=Phase2Config(T=p["phase2.cycle"], w1=p["phase2.w1"], w2=p["phase2.w2"],
                            v_max=p["phase2.max_velocity"],
                            approach_velocity=p["phase2.approach_velocity"]),
        law=p["phase2.law"], driving_joint=(dj - 1) if dj > 0 else None,
        pole=pole_at_period(p["control.pole"], p["control.period"], p["control.pole_period"]),
        hold_pole=pole_at_period(p["control.hold_pole"], p["control.period"],
                                 p["control.pole_period"]),
        integral_time=p["control.integral_time"],
        hold_dither=p["control.hold_dither"] * p["sim.quantization"],
        estimator=estimator_config(p),
        settle_at=(p["scenario.t_final"] - p["phase2.settle_time"]
                   if p["phase2.settle_time"] > 0 else None),
        deadline=p["scenario.t_final"] if p["phase2.settle_time"] > 0 else None,
        identify=p["phase2.identify"], hold_replan=p["phase2.hold_replan"],
        gravity_hold=p["phase2.gravity_hold"],
        velocity_std=sensor_model(p).noise_std()[1],
        disturbance_gain=p["control.disturbance_gain"],
        command_delay=p["control.command_delay"], decision_lead=p["control.decision_lead"])


def estimator_config(p: Params) -> EstimatorConfig:
    """The controller's filter; -1 takes the sim's sensor noise and quantization (one params
    file, one arm)."""
    sq, sv = sensor_model(p).noise_std()
    if p["sim.quantization"] > 0:
        # a differenced velocity says nothing the positions do not (and lags them by half a
        # sample): the filter estimates the velocity from q alone
        sv = DIFFERENCED_VELOCITY_STD
    return EstimatorConfig(position_std=sq if p["estimator.position_std"] == -1.0
                           else p["estimator.position_std"],
                           velocity_std=sv if p["estimator.velocity_std"] == -1.0
                           else p["estimator.velocity_std"],
                           accel_std=p["estimator.accel_std"],
                           accel_relative=p["estimator.accel_relative"],
                           quantization=p["sim.quantization"],
                           coupled=p["estimator.coupled"],
                           adapt_min=p["estimator.adapt_min"],
                           disturbance_time=p["estimator.disturbance_time"])


DIFFERENCED_VELOCITY_STD = 1e3   # [rad/s]: "no velocity measurement" for the filter


def controller(p: Params, model: Robot) -> FaultTolerantController:
    return FaultTolerantController(model.with_own_data(), controller_config(p))


def detector(p: Params, model: Robot) -> tuple[MomentumObserver, FaultIsolator]:
    """The supervisor's momentum observer and isolator (on the model, not the truth)."""
    th = np.array(p["detector.thresholds"], dtype=float)
    c = p["model.com_error"] if p["detector.com_uncertainty"] == -1.0 else \
        p["detector.com_uncertainty"]
    if c > 0:
        th = th + com_margin(model, c)
    sq, sv = sensor_model(p).noise_std()     # what the readings' errors really are
    if p["estimator.position_std"] != -1.0:
        sq = p["estimator.position_std"]
    if p["estimator.velocity_std"] != -1.0:
        sv = p["estimator.velocity_std"]
    return (MomentumObserver(model.with_own_data(), p["detector.gain"], sq, sv,
                             differenced=p["sim.quantization"] > 0),
            FaultIsolator(th, p["detector.persistence"], p["detector.relative_threshold"],
                          p["detector.noise_margin"], p["detector.dynamic_threshold"],
                          settle_samples(p["detector.gain"], p["control.period"])))


def plant_faults(p: Params) -> list[Fault]:
    """The faults the plant gets from ``fault.*`` (the first, and an optional second)."""
    out = [Fault(joint=p["fault.joint"] - 1, time=p["fault.time"],
                 mode=p["fault.mode"] if p["fault.joint"] > 0 else "none",
                 scale=p["fault.scale"])]
    if p["fault.second_joint"] > 0:
        out.append(Fault(joint=p["fault.second_joint"] - 1, time=p["fault.second_time"],
                         mode="free_swinging"))
    return out


def sensor_model(p: Params) -> SensorModel:
    return SensorModel(p["sim.noise_position"], p["sim.noise_velocity"], p["sim.noise_seed"],
                       quantization=p["sim.quantization"], period=p["control.period"])


def simulated_arm(p: Params, robot: Robot | None = None) -> SimulatedArm:
    """The plant, its faults and its sensors, as the sim node and the offline runner use it."""
    return SimulatedArm(robot or plant_robot(p), np.array(p["scenario.q0"]),
                        dt=p["sim.dt"], period=p["control.period"], faults=plant_faults(p),
                        sensor=sensor_model(p), integrator=p["sim.integrator"],
                        tolerance=p["sim.tolerance"], stiff=p["sim.stiff"])
