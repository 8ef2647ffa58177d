"""Parameters shared by the offline runner and the three nodes.

One table (name, type, default, description, check) so ``ftc_scenario`` and the nodes read the
same ROS 2 params file (``/**: ros__parameters:``) and reject the same bad values with the
same message naming the parameter.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Iterable

import yaml

from .faults import FAULT_MODES


class ParameterError(ValueError):
    def __init__(self, name: str, message: str) -> None:
        super().__init__(f"parameter {name}: {message}")
        self.name = name


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    name: str
    kind: str            # "double" | "int" | "bool" | "string" | "double[]" | "string[]"
    default: Any
    description: str
    check: Callable[[Any], str | None] | None = None
    length: int | None = None
    per_joint: bool = False   # one element per joint of the arm (checked once it is known)


def _positive(x):
    return None if x > 0 else "must be > 0"


def _fraction(x):
    return None if 0 <= x < 1 else "must be in [0, 1)"


def _nonneg(x):
    return None if x >= 0 else "must be >= 0"


def _one_of(options: Iterable[str]):
    opts = tuple(options)
    return lambda x: None if x in opts else f"must be one of {', '.join(opts)}"


def _int_range(lo: int, hi: int):
    return lambda x: None if lo <= x <= hi else f"must be in [{lo}, {hi}]"


def _nonempty(x):
    return None if x.strip() else "must not be empty"


def _auto_or_nonneg(x):
    return None if x == -1.0 or x >= 0 else "must be >= 0, or -1 (auto)"


def _all_positive(xs):
    return None if all(x > 0 for x in xs) else "every element must be > 0"


def _all_nonneg(xs):
    return None if all(x >= 0 for x in xs) else "every element must be >= 0"


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("scenario.q0", "double[]", [-1.57, -1.05, 1.05, 0.20, 3.00, 0.52],
              "initial joint positions q(0) [rad]", per_joint=True),
    ParamSpec("scenario.q_nominal_goal", "double[]", [0.19, 1.07, 0.44, 1.11, 1.64, 0.70],
              "pre-failure goal q~ of the nominal motion [rad]", per_joint=True),
    ParamSpec("scenario.p_desired", "double[]", [0.594, 0.288, -0.393],
              "target task-point position p^d in the base frame [m]", length=3),
    ParamSpec("scenario.t_final", "double", 35.0, "end of the run t_f [s]", _positive),
    ParamSpec("robot.urdf", "string", "puma600",
              "the arm: puma600 (built in), ur3/ur5/ur10/panda (example-robot-data), "
              "package://pkg/path.urdf or a URDF file", _nonempty),
    ParamSpec("robot.tool_frame", "string", "",
              "URDF frame the tool is fixed to; the arm is the chain from the root to it "
              "('': the arm's default, dh_frame_6 / tool0 / panda_link8)"),
    ParamSpec("robot.tool_offset", "double", 0.10,
              "task point on the tool frame's z axis [m] (errata: the PUMA's p^d needs ~0.10 m)",
              _nonneg),
    ParamSpec("robot.tool_mass", "double", 0.0, "tool point mass [kg]", _nonneg),
    ParamSpec("robot.tool_com", "double[]", [0.0, 0.0, 0.10],
              "tool COM in the tool frame [m]", length=3),
    ParamSpec("robot.armature", "bool", False,
              "add reflected rotor inertia Jm G^2 (errata: removes phase-2 authority)"),
    ParamSpec("robot.viscous", "double[]", [0.0] * 6,
              "plant viscous friction per joint [N m s/rad]", _all_nonneg,
              per_joint=True),
    ParamSpec("robot.coulomb", "double[]", [0.0] * 6,
              "plant Coulomb friction per joint [N m]", _all_nonneg, per_joint=True),
    ParamSpec("robot.coulomb_knee", "double", 1e-5,
              "plant Coulomb law's knee tanh(qdot / knee) [rad/s]: below breakaway a joint "
              "creeps at knee atanh(tau / coulomb)", _positive),
    ParamSpec("model.mass_scale", "double[]", [1.0] * 6,
              "controller/detector model error: per-link mass and inertia factor",
              _all_positive, per_joint=True),
    ParamSpec("model.com_error", "double", 0.0,
              "controller/detector model error: every link's COM moved by a random vector of "
              "length up to this, uniform in the ball (0: exact COMs) [m]", _nonneg),
    ParamSpec("model.com_error_seed", "int", 0, "seed of the COM errors"),
    ParamSpec("fault.joint", "int", 5, "failed joint 1..n, in the arm's joint order (0: no fault)",
              _nonneg),
    ParamSpec("fault.time", "double", 2.5, "fault injection time [s]", _nonneg),
    ParamSpec("fault.mode", "string", "free_swinging", "fault mode", _one_of(FAULT_MODES)),
    ParamSpec("fault.scale", "double", 0.0, "torque_loss: delivered fraction of the command",
              _nonneg),
    ParamSpec("fault.second_joint", "int", 0,
              "a second joint 1..n that fails free-swinging during the recovery (0: none)",
              _nonneg),
    ParamSpec("fault.second_time", "double", 10.0, "injection time of the second failure [s]",
              _nonneg),
    ParamSpec("control.period", "double", 0.01, "control sampling period [s]", _positive),
    ParamSpec("control.pole", "double", 0.5,
              "discrete closed-loop pole of the joint feedback per control.pole_period "
              "(0 = deadbeat)", _fraction),
    ParamSpec("control.pole_period", "double", 0.01,
              "the period control.pole and control.hold_pole are given for: at another "
              "control.period each becomes pole^(period / pole_period), the same bandwidth "
              "in rad/s, so a faster loop is not a stiffer one (a stiff loop at 2 ms "
              "diverges when the command comes one period later than predicted; 0: the "
              "poles per control.period) [s]", _nonneg),
    ParamSpec("control.command_delay", "int", 0,
              "periods between a state and the interval its answer acts over (0: the one "
              "right after it, as ftc_sim's; ros2_control: 1 or more): the controller answers "
              "the state predicted for then with the commands in flight (a Smith predictor)",
              _int_range(0, 10)),
    ParamSpec("control.replan_latency", "double", 0.0,
              "offline runs: the re-plan after a failure lands this long after the detection, "
              "and one around a link that friction holds this long after it was asked (as "
              "in realtime, where they are computed beside the control loop; meanwhile the "
              "actuated joints keep their reference, the failed joint free) [s]", _nonneg),
    ParamSpec("control.async_replan", "bool", True,
              "realtime: compute the re-plan (and one around a link that friction holds) in a "
              "worker process while the controller keeps "
              "commanding every period (false: in the state's callback, which holds the "
              "control loop for its 0.1-0.5 s)"),
    ParamSpec("control.decision_lead", "double", 0.0,
              "phase-2 decisions are asked this long [s] before the instant they act at, "
              "from the free link's predicted coast, the actuated joints held meanwhile "
              "(0: each decided at its instant, in the control step). A realtime controller "
              "with control.async_replan computes them in its worker process, at least two "
              "periods ahead and further when its decisions take longer",
              _nonneg),
    ParamSpec("control.hold_pole", "double", 0.5,
              "the joint feedback's pole while gravity holds the free link with noisy sensors "
              "(softer: less jitter, more lag; docs/tuning.md); a quantized encoder keeps "
              "control.pole", _fraction),
    ParamSpec("control.hold_dither", "double", 3.0,
              "with a quantized encoder (sim.quantization), the held joints' dither while "
              "gravity holds the free link, at most this many encoder steps on each joint, "
              "along directions that put no torque on the free joint: each crossing of a cell "
              "tells the filter where the joint is (0: none)", _nonneg),
    ParamSpec("control.integral_time", "double", 0.3,
              "integral time of the joint feedback, against model error (0: off) [s]", _nonneg),
    ParamSpec("control.disturbance_gain", "double", 50.0,
              "gain of the controller's disturbance observer (a momentum observer on its "
              "model whose estimate of what the model leaves out is taken off in the PFL; "
              "0: off) [1/s]", _nonneg),
    ParamSpec("sim.integrator", "string", "dopri5",
              "the plant's integrator: dopri5 (Dormand-Prince 5(4), error-controlled to "
              "sim.tolerance, cut at command changes and fault onsets), rk4 (fixed step "
              "sim.dt) or mujoco (MuJoCo's RK4 at sim.dt, compiled; needs mujoco-core; no "
              "Coulomb friction)", _one_of(("rk4", "dopri5", "mujoco"))),
    ParamSpec("sim.dt", "double", 0.001,
              "plant RK4 step (sim.integrator rk4 or mujoco) [s]", _positive),
    ParamSpec("sim.tolerance", "double", 1e-9,
              "sim.integrator dopri5: relative and absolute error per step on (q, qdot)",
              _positive),
    ParamSpec("sim.stiff", "bool", True,
              "sim.integrator dopri5 with Coulomb friction: where the friction's knee makes "
              "the dynamics stiff (dopri5 would need more than a few steps a period to stay "
              "stable), the step may be the linearly implicit Euler method extrapolated (a "
              "W-method, as SEULEX), error-controlled to sim.tolerance: whichever of the two "
              "advanced more per evaluation lately; false: dopri5 throughout"),
    ParamSpec("sim.mode", "string", "lockstep", "lockstep or realtime",
              _one_of(("lockstep", "realtime"))),
    ParamSpec("sim.interface", "string", "ftc",
              "what ftc_sim plays: 'ftc' (its own commands, marked states, the start handshake "
              "and brakes) or 'ros2_control' (a controller manager's stack, realtime only: "
              "Float64MultiArray commands on interface.command_topic held until the next, "
              "/joint_states as joint_state_broadcaster publishes them, /clock every physics "
              "step, no handshake, no brakes service; docs/ros2_control.md)",
              _one_of(("ftc", "ros2_control"))),
    ParamSpec("sim.state_rate", "double", 0.0,
              "sim.interface ros2_control: joint_state_broadcaster's publish rate [Hz], a "
              "divisor of the control rate (0: every control period)", _nonneg),
    ParamSpec("sim.drop_states", "double", 0.0,
              "sim.interface ros2_control: the fraction of /joint_states samples lost in "
              "transport, drawn with sim.noise_seed (a test of the readers)",
              lambda x: None if 0.0 <= x < 1.0 else "must be in [0, 1)"),
    ParamSpec("sim.wait_for_supervisor", "bool", True,
              "lockstep: also wait for the supervisor's verdict before stepping (realtime: "
              "before the clock starts)"),
    ParamSpec("sim.expected_subscribers", "int", 0,
              "lockstep: /joint_states readers to wait for before step 0 (0: the nodes only)",
              _int_range(0, 100)),
    ParamSpec("sim.start_timeout", "double", 10.0,
              "realtime: the wall clock starts when the controller has answered state 0 "
              "(and, with sim.wait_for_supervisor, the supervisor has judged it), or this "
              "long after the first offer of state 0 regardless (0: at once, a plant that "
              "waits for no one) [s]", _nonneg),
    ParamSpec("sim.early_step", "bool", False,
              "realtime: integrate a step when its command arrives and only publish it at the "
              "tick (false: integrate at the tick; docs/tuning.md)"),
    ParamSpec("sim.stamp_offset", "double", 0.0,
              "sim.interface ros2_control: added to every stamp it publishes, /clock too (a "
              "stack whose clock did not start with the run: test interface.time_origin "
              "first_state with it) [s]", _nonneg),
    ParamSpec("sim.command_delay_steps", "int", 0,
              "offline runs and sim.interface ros2_control: each command acts this many "
              "periods later, and the plant does not say which one acts", _int_range(0, 10)),
    ParamSpec("sim.command_timeout", "double", 0.05,
              "realtime: a command older than this is lost and the brakes engage [s]", _positive),
    ParamSpec("sim.record", "string", "",
              "record the run to this .mcap file from inside ftc_sim's process (what "
              "ftc_record writes, without a fourth process on the step's path; '': no bag)"),
    ParamSpec("sim.noise_position", "double", 0.0, "sensor noise std on q [rad]", _nonneg),
    ParamSpec("sim.noise_velocity", "double", 0.0, "sensor noise std on qdot [rad/s]", _nonneg),
    ParamSpec("sim.noise_seed", "int", 0, "seed of the sensor noise"),
    ParamSpec("sim.quantization", "double", 0.0,
              "encoder resolution [rad]: q rounded to it and qdot from the difference of two "
              "readings one control period apart (0: exact q, a tachometer qdot); e.g. "
              "2.4e-5 = 2 pi / 2^18", _nonneg),
    ParamSpec("phase1.duration", "double", 5.0,
              "T1: phase 1 ends T1 after the start of the motion [s]", _positive),
    ParamSpec("phase1.min_remaining", "double", 2.0,
              "phase 1 lasts at least this long after the detection [s]", _positive),
    ParamSpec("phase2.cycle", "double", 1.0, "T: length of a phase-2 cycle [s]", _positive),
    ParamSpec("phase2.w1", "double", 2.0, "W1 of eq. 20 (paper law)", _nonneg),
    ParamSpec("phase2.w2", "double", 1.0, "W2 of eq. 20 (paper law)", _nonneg),
    ParamSpec("phase2.law", "string", "predictive", "phase-2 law: paper or predictive",
              _one_of(("paper", "predictive"))),
    ParamSpec("phase2.driving_joint", "int", 0, "i_nz 1..n (0: automatic)", _nonneg),
    ParamSpec("phase2.max_velocity", "double", 1.5,
              "peak velocity limit of the driving joint [rad/s]", _positive),
    ParamSpec("phase2.approach_velocity", "double", 0.4,
              "predictive law: free-joint speed of the final approach [rad/s]", _positive),
    ParamSpec("phase2.identify", "bool", True,
              "predictive law: identify the coupling (a2bar, a3bar, qB_offset) and the free "
              "joint's viscous decay from the measured motion by least squares on the "
              "passive row, instead of trusting the model's (false: the model's, with a "
              "learnt gain)"),
    ParamSpec("phase2.hold_replan", "bool", True,
              "predictive law: a free link that friction holds (at rest after a cycle predicted "
              "to leave it moving) is not walked: q^d is re-planned with q_B where it is and "
              "the gravity torque on it kept at what friction holds there, and the arm moves "
              "there slowly enough for the link to stay held"),
    ParamSpec("phase2.gravity_hold", "bool", True,
              "predictive law: once landed (or, past the settle time, at rest near q_B^d) the "
              "free link is held by gravity: its axis is tilted by micro-radians in the task's "
              "null space, a PID on q_B - q_B^d (false: the held joints stay at q_A^d and the "
              "landed link is only neutrally at rest)"),
    ParamSpec("phase2.settle_time", "double", 6.0,
              "predictive law: this long before scenario.t_final a run not landed stops trying"
              " and only brakes the free link, so it never ends spinning (0: never) [s]",
              _nonneg),
    ParamSpec("supervisor.state_file", "string", "auto",
              "where the supervisor keeps the failure state across a restart ('auto': "
              "$ROS_HOME/ftc/supervisor_domain<ROS_DOMAIN_ID>.json; '': not kept)"),
    ParamSpec("supervisor.command_delay", "int", 2,
              "realtime, a plant that does not mark which command it applied: the periods a "
              "command may take to reach the actuators; each threshold covers the spread of "
              "the commands that may be in effect", lambda x: None if x >= 0 else "must be >= 0"),
    ParamSpec("supervisor.commands", "string", "ftc",
              "what the supervisor judges the states with: 'ftc' (the controller's answers on "
              "/ftc/effort_command, each stamped with the state it answers) or "
              "'ros2_control' (the std_msgs/Float64MultiArray on interface.command_topic, "
              "in interface.command_joints order, from interface.controller_node: any "
              "controller's; unstamped, each taken as the answer to the newest state here, "
              "realtime only; with interface.gravity_compensated the model's g(q) is added "
              "back)", _one_of(("ftc", "ros2_control"))),
    ParamSpec("supervisor.restore_window", "double", 30.0,
              "a kept failure state is restored only if the run's sim time resumed within "
              "this long of when it was last written (else it is another run) [s]", _positive),
    ParamSpec("control.wait_for_verdict", "bool", False,
              "lockstep: answer a state only after the supervisor's verdict on it (three "
              "hops a step, sim -> supervisor -> controller -> sim); false: answer at once, "
              "in parallel with the verdict, and again if it reports a new failure"),
    ParamSpec("control.resync_timeout", "double", 1.0,
              "realtime: a controller that joins mid-run waits this long (wall) for the "
              "supervisor's verdict before answering without failure information [s]",
              _positive),
    ParamSpec("estimator.position_std", "double", -1.0,
              "sensor noise on q the controller's Kalman filter assumes (-1: sim.noise_position"
              " and sim.quantization; 0 with velocity_std 0: no filter) [rad]", _auto_or_nonneg),
    ParamSpec("estimator.velocity_std", "double", -1.0,
              "sensor noise on qdot the filter assumes (-1: sim.noise_velocity and the "
              "differenced quantization) [rad/s]",
              _auto_or_nonneg),
    ParamSpec("estimator.accel_std", "double", 1e-4,
              "the filter's process noise at rest: the model's acceleration error [rad/s^2]",
              _positive),
    ParamSpec("estimator.accel_relative", "double", 0.2,
              "... plus this fraction of the predicted acceleration (model mass error)",
              _nonneg),
    ParamSpec("estimator.coupled", "bool", True,
              "one Kalman filter over all joints, its covariance through the model's "
              "linearised dynamics (false: a filter per joint, the filter of earlier releases)"),
    ParamSpec("estimator.adapt_min", "double", 0.005,
              "coupled filter: each joint's process noise is scaled by s in [adapt_min, 1], "
              "learnt from its innovations (1, or a quantized encoder: not adapted; "
              "docs/tuning.md)",
              lambda x: None if 0 < x <= 1 else "must be in (0, 1]"),
    ParamSpec("estimator.disturbance_time", "double", 0.0,
              "the filter's prediction takes in the controller's disturbance estimate "
              "(control.disturbance_gain), low-passed over this time (0: not; helps sensor "
              "noise with model error, costs where the model is exact: docs/tuning.md) [s]",
              _nonneg),
    ParamSpec("detector.gain", "double", 200.0, "momentum observer gain K [1/s]", _positive),
    ParamSpec("detector.thresholds", "double[]", [0.05, 0.05, 0.05, 0.01, 1e-3, 1e-3],
              "residual thresholds per joint [N m]", _all_positive, per_joint=True),
    ParamSpec("detector.relative_threshold", "double", 0.25,
              "adds this fraction of |commanded torque| to each threshold (model error margin)",
              _fraction),
    ParamSpec("detector.dynamic_threshold", "double", 0.05,
              "once a failure is known, each other joint's threshold adds this fraction of "
              "its momentum balance's terms |M dqdot|/h + |dM qdot|/h + |beta| (the "
              "recovery's fast motion)",
              _fraction),
    ParamSpec("detector.noise_margin", "double", 6.0,
              "each threshold also adds this many std of the residual the sensor noise makes "
              "(from M(q), the gain and estimator.*_std)", _nonneg),
    ParamSpec("detector.com_uncertainty", "double", -1.0,
              "how well the model knows the COMs: each threshold adds the largest gravity "
              "torque error that makes, g c sum of the masses it carries (-1: "
              "model.com_error; 0: none) [m]", _auto_or_nonneg),
    ParamSpec("detector.persistence", "int", 1, "samples over threshold before a trip",
              _int_range(1, 1000)),
    ParamSpec("interface.sim_node", "string", "ftc_sim",
              "the node allowed to publish /joint_states and /clock (others are named on "
              "/diagnostics and ignored)", _nonempty),
    ParamSpec("interface.state_node", "string", "",
              "the node allowed to publish /joint_states, where it is not interface.sim_node "
              "(a ros2_control stack: joint_state_broadcaster; '': interface.sim_node)"),
    ParamSpec("interface.clock_node", "string", "",
              "the node allowed to publish /clock, where it is not interface.sim_node (a "
              "simulator under ros2_control; '': interface.sim_node)"),
    ParamSpec("interface.controller_node", "string", "ftc_controller",
              "the node allowed to publish /ftc/effort_command", _nonempty),
    ParamSpec("interface.commands", "string", "ftc",
              "how the controller commands the arm: 'ftc' (sensor_msgs/JointState on "
              "/ftc/effort_command, what ftc_sim reads) or 'ros2_control' (also "
              "std_msgs/Float64MultiArray on interface.command_topic, what an "
              "effort_controllers/JointGroupEffortController reads); /ftc/effort_command "
              "stays the supervisor's record of each answer either way",
              _one_of(("ftc", "ros2_control"))),
    ParamSpec("interface.command_topic", "string", "/effort_controller/commands",
              "ros2_control commands: the effort controller's command topic", _nonempty),
    ParamSpec("interface.gravity_compensated", "bool", False,
              "ros2_control commands: the arm's effort interface adds gravity itself (a "
              "Franka's does): the commands sent there leave the model's g(q) of the state "
              "answered out; /ftc/effort_command keeps the whole torque"),
    ParamSpec("interface.safe_stop", "string", "brakes",
              "a second failure's safe stop: 'brakes' (std_srvs/SetBool true on "
              "interface.brakes_service, ftc_sim's by default), 'trigger' (std_srvs/Trigger on "
              "it: a lab's own stop, e.g. a switch to a fallback controller) or 'hold' (no "
              "call); the controller holds the actuated joints in every case",
              _one_of(("brakes", "trigger", "hold"))),
    ParamSpec("interface.brakes_service", "string", "/ftc_sim/brakes",
              "the safe stop's service (interface.safe_stop brakes or trigger)", _nonempty),
    ParamSpec("interface.command_joints", "string[]", [],
              "ros2_control commands: the effort controller's joints, in its order (its "
              "'joints' parameter; []: the URDF's joint order); every actuated joint of the "
              "arm once"),
    ParamSpec("interface.supervisor_node", "string", "ftc_supervisor",
              "the node allowed to publish /ftc/supervisor/step and /ftc/fault", _nonempty),
    ParamSpec("interface.time_origin", "string", "zero",
              "where the run's t = 0 is on the clock /joint_states is stamped with: 'zero' "
              "(the stamps are the run's time: ftc_sim, a simulator's /clock started with the "
              "run) or 'first_state' (any clock: a hardware arm's system time, a simulator "
              "started earlier; the run starts at the first state the controller answers, "
              "whose stamp it latches on /ftc/run_origin for the supervisor; ftc's own topics "
              "stay on the run's time; docs/ros2_control.md)",
              _one_of(("zero", "first_state"))),
)
SPEC_BY_NAME = {s.name: s for s in SPECS}


def default(name: str) -> Any:
    """The parameter's default: what a core config class uses for its own defaults, so the
    table is the one source of them."""
    return SPEC_BY_NAME[name].default


def _yaml_float(x: Any) -> Any:
    """PyYAML reads 5e-5 (no dot) as a string; ROS's parser reads it as a double."""
    if isinstance(x, str):
        try:
            return float(x)
        except ValueError:
            return x
    return x


def coerce(spec: ParamSpec, value: Any) -> Any:
    """Type-check one value; raises ParameterError naming the parameter."""
    name = spec.name
    if spec.kind == "double":
        value = _yaml_float(value)
    elif spec.kind == "double[]" and isinstance(value, (list, tuple)):
        value = [_yaml_float(x) for x in value]
    try:
        if spec.kind == "double":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError
            out: Any = float(value)
            if not math.isfinite(out):
                raise ParameterError(name, f"must be finite, got {value!r}")
        elif spec.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError
            out = int(value)
        elif spec.kind == "bool":
            if not isinstance(value, bool):
                raise TypeError
            out = value
        elif spec.kind == "string":
            if not isinstance(value, str):
                raise TypeError
            out = value
        elif spec.kind == "string[]":
            if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) for x in value):
                raise TypeError
            out = list(value)
        else:
            if not isinstance(value, (list, tuple)) or any(
                    isinstance(x, bool) or not isinstance(x, (int, float)) for x in value):
                raise TypeError
            out = [float(x) for x in value]
            if not all(math.isfinite(x) for x in out):
                raise ParameterError(name, f"must be finite, got {value!r}")
            if spec.length is not None and len(out) != spec.length:
                raise ParameterError(name, f"must have {spec.length} elements, got {len(out)}")
    except TypeError:
        raise ParameterError(name, f"expected {spec.kind}, got {value!r}") from None
    if spec.check is not None:
        msg = spec.check(out)
        if msg:
            raise ParameterError(name, f"{msg}, got {value!r}")
    return out


# Parameters that were in the table and are gone, with the reason (a params file naming one
# gets that reason, not just "unknown").
REMOVED: dict[str, str] = {
    "phase2.epsilon": "removed: the paper's epsilon ends the pseudospace velocity nu_nz^d of "
                      "eq. 24; ftc realises the reduced-order model by collocated partial "
                      "feedback linearisation (errata), which has no nu, so it never had an "
                      "effect -- delete it from the params file",
}


class Params(dict):
    """name -> value, every SPECS entry present and checked."""

    @classmethod
    def defaults(cls) -> "Params":
        return cls({s.name: s.default for s in SPECS})

    def updated(self, values: dict[str, Any], strict: bool = True) -> "Params":
        out = Params(self)
        for k, v in values.items():
            if k not in SPEC_BY_NAME:
                if strict and k in REMOVED:
                    raise ParameterError(k, REMOVED[k])
                if strict:
                    raise ParameterError(k, "unknown parameter")
                continue
            out[k] = coerce(SPEC_BY_NAME[k], v)
        check_consistency(out)
        return out


def joint_count(p: dict[str, Any]) -> int:
    """n of the arm ``robot.urdf`` / ``robot.tool_frame`` names (raises ParameterError)."""
    from .description import DescriptionError, load_arm
    try:
        return load_arm(p["robot.urdf"], p["robot.tool_frame"]).model.nv
    except DescriptionError as exc:
        raise ParameterError(exc.param, str(exc)) from None


def _check_per_joint(p: dict[str, Any], n: int) -> None:
    """Every per-joint vector has n elements.  A uniform default (no friction, scale 1) is
    the same for every arm and is widened to n; any other default is the PUMA 600's."""
    for s in SPECS:
        if not s.per_joint or len(p[s.name]) == n:
            continue
        if p[s.name] == s.default and len(set(s.default)) == 1:
            p[s.name] = [s.default[0]] * n
            continue
        whose = (" (the PUMA 600's default: set it for this arm)" if p[s.name] == s.default
                 else "")
        raise ParameterError(s.name, f"has {len(p[s.name])} elements but {p['robot.urdf']} has "
                             f"{n} joints{whose}")


def check_consistency(p: dict[str, Any]) -> None:
    n = joint_count(p)
    _check_per_joint(p, n)
    if p["robot.armature"] and p["robot.urdf"] != "puma600":
        raise ParameterError("robot.armature", "rotor inertias are known for the PUMA 600 "
                             f"only, not {p['robot.urdf']}: set it false")
    for name in ("fault.joint", "fault.second_joint", "phase2.driving_joint"):
        if p[name] > n:
            raise ParameterError(name, f"must be in [0, {n}] ({p['robot.urdf']} has {n} "
                                 f"joints), got {p[name]}")
    ratio = p["control.period"] / p["sim.dt"]
    if p["sim.integrator"] in ("rk4", "mujoco") and (abs(ratio - round(ratio)) > 1e-9
                                                     or round(ratio) < 1):
        raise ParameterError("sim.dt", "control.period must be a whole multiple of sim.dt")
    if p["sim.integrator"] == "mujoco" and any(c != 0 for c in p["robot.coulomb"]):
        raise ParameterError("sim.integrator", "mujoco does not model Coulomb friction "
                             "(robot.coulomb): use dopri5")
    if p["fault.second_joint"] and p["fault.second_joint"] == p["fault.joint"]:
        raise ParameterError("fault.second_joint", "must differ from fault.joint")
    if p["phase2.driving_joint"] and p["phase2.driving_joint"] == p["fault.joint"]:
        raise ParameterError("phase2.driving_joint", "must differ from fault.joint")
    if p["supervisor.commands"] == "ros2_control" and p["sim.mode"] != "realtime":
        raise ParameterError("supervisor.commands", "an effort controller's commands carry "
                             "no stamp to match a lockstep step with: set sim.mode realtime")
    _check_stack(p)


def _check_stack(p: dict[str, Any]) -> None:
    """sim.interface ros2_control: what a controller manager's stack is."""
    if p["sim.interface"] != "ros2_control":
        if p["sim.stamp_offset"]:
            raise ParameterError("sim.stamp_offset", "ftc_sim's own interface keeps the run's "
                                 "time on its stamps: set sim.interface ros2_control")
        return
    if p["sim.mode"] != "realtime":
        raise ParameterError("sim.interface", "a ros2_control stack does not wait for its "
                             "readers: set sim.mode realtime")
    if p["interface.commands"] != "ros2_control":
        raise ParameterError("sim.interface", "a ros2_control stack takes its effort "
                             "controller's commands: set interface.commands ros2_control")
    if p["sim.state_rate"] > 0:
        every = 1.0 / (p["sim.state_rate"] * p["control.period"])
        if abs(every - round(every)) > 1e-9 or round(every) < 1:
            raise ParameterError("sim.state_rate", "must divide the control rate "
                                 f"(1 / control.period = {1 / p['control.period']:g} Hz)")


def _flatten(prefix: str, d: Any, out: dict[str, Any]) -> None:
    if isinstance(d, dict):
        for k, v in d.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = d


def read_params_file(path: str, node_name: str | None = None) -> dict[str, Any]:
    """Parameters of a ROS 2 params file for ``/**`` (and ``node_name`` if given), flattened."""
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ParameterError("--params-file", f"no such file: {path}") from None
    except yaml.YAMLError as exc:
        raise ParameterError("--params-file", f"{path} is not valid YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise ParameterError("--params-file", f"{path}: expected a mapping of node names")
    out: dict[str, Any] = {}
    for key, body in doc.items():
        if key in ("/**", "**") or (node_name and key.lstrip("/") == node_name):
            if not isinstance(body, dict) or "ros__parameters" not in body:
                raise ParameterError("--params-file", f"{path}: {key} lacks ros__parameters")
            _flatten("", body["ros__parameters"], out)
    return out


def parse_set(items: Iterable[str]) -> dict[str, Any]:
    """--set name=value (value parsed as YAML: 0.5, [1, 2], true, paper)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ParameterError(item, "--set expects name=value")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = yaml.safe_load(v)
        except yaml.YAMLError as exc:
            raise ParameterError(k.strip(), f"cannot parse {v!r}: {exc}") from None
    return out


def load_for_cli(prog: str, path: str | None, sets: Iterable[str] = ()) -> "Params | None":
    """load() for a command-line tool: None after printing the error (the tool exits 2)."""
    import sys
    try:
        return load(path, sets)
    except ParameterError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return None


def load(path: str | None, sets: Iterable[str] = (), node_name: str | None = None,
         strict: bool = True) -> Params:
    values = read_params_file(path, node_name) if path else {}
    values.update(parse_set(sets))
    values.pop("use_sim_time", None)
    return Params.defaults().updated(values, strict=strict)


RUNTIME_CHANGEABLE = ("fault.joint", "fault.time", "fault.mode", "fault.scale",
                      "fault.second_joint", "fault.second_time")


def markdown_table() -> str:
    """The parameter table for the README, generated from SPECS (a test keeps them equal)."""
    def fmt(v):
        if isinstance(v, bool):
            return str(v).lower()
        if isinstance(v, str):
            return f"`{v!r}`" if v else "`''`"
        if isinstance(v, list):
            return "`[" + ", ".join(x if isinstance(x, str) else f"{x:g}" for x in v) + "]`"
        return f"`{v:g}`" if isinstance(v, float) else f"`{v}`"
    lines = ["| parameter | type | default | meaning [unit] |", "|---|---|---|---|"]
    for s in SPECS:
        star = " (run time, sim)" if s.name in RUNTIME_CHANGEABLE else ""
        desc = s.description.replace("|", "\\|")
        lines.append(f"| `{s.name}`{star} | {s.kind} | {fmt(s.default)} | {desc} |")
    return "\n".join(lines)
