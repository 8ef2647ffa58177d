"""Message mapping without a ROS graph: round trips and clear errors on bad input."""

import math

import numpy as np

from ftc_core.detector import Detection
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ftc_ros.mapping import (MessageError, clamp_effort, effort_command_from_msg,
                             effort_command_to_msg, fault_from_msg, fault_to_msg,
                             joint_state_from_msg, joint_state_to_msg, step_of, time_from_msg,
                             time_to_msg, verdict_from_msg, verdict_to_msg)

NAMES = [f"joint_{i}" for i in range(1, 7)]
Q = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])


def test_joint_state_round_trip_exact():
    msg = joint_state_to_msg(2.51, Q, 2 * Q, 3 * Q)
    t, q, v, e = joint_state_from_msg(msg)
    assert t == pytest.approx(2.51, abs=1e-9) and step_of(t, 0.01) == 251
    assert np.array_equal(q, Q) and np.array_equal(v, 2 * Q) and np.array_equal(e, 3 * Q)
    assert msg.name == NAMES


def test_joint_state_any_order_is_reordered():
    msg = joint_state_to_msg(0.0, Q, Q, Q)
    perm = [5, 0, 4, 1, 3, 2]
    msg.name = [NAMES[i] for i in perm]
    msg.position = [float(Q[i]) for i in perm]
    msg.velocity = [float(Q[i]) for i in perm]
    msg.effort = [float(Q[i]) for i in perm]
    _, q, _, _ = joint_state_from_msg(msg)
    assert np.array_equal(q, Q)


@pytest.mark.parametrize("mutate, kind", [
    (lambda m: setattr(m, "position", [math.nan] + list(m.position[1:])), "non_finite"),
    (lambda m: setattr(m, "velocity", [math.inf] * 6), "non_finite"),
    (lambda m: setattr(m, "position", list(m.position[:5])), "wrong_length"),
    (lambda m: setattr(m, "name", NAMES[:5] + ["elbow"]), "missing_names"),
    (lambda m: setattr(m, "name", NAMES[:5] + ["joint_5"]), "duplicate_names"),
    (lambda m: setattr(m, "name", []), "empty"),
])
def test_bad_joint_state_is_a_clear_error(mutate, kind):
    msg = joint_state_to_msg(0.0, Q, Q, Q)
    mutate(msg)
    with pytest.raises(MessageError) as exc:
        joint_state_from_msg(msg)
    assert exc.value.kind == kind


def _broadcaster_msg(effort=True) -> JointState:
    """A /joint_states sample as ros2_control's joint_state_broadcaster publishes it: names
    in alphabetical order, a gripper joint appended, frame_id base_link, effort NaN where
    the hardware has no effort state interface (here: all but joint_2)."""
    names = sorted(NAMES + ["finger_joint"])
    msg = JointState()
    msg.header.stamp = time_to_msg(1.25)
    msg.header.frame_id = "base_link"
    msg.name = names + ["gripper_joint"]
    val = {n: float(Q[NAMES.index(n)]) if n in NAMES else 0.04 for n in names}
    msg.position = [val[n] for n in names] + [0.01]
    msg.velocity = [2 * val[n] for n in names] + [0.0]
    if effort:
        msg.effort = [3 * val[n] if n == "joint_2" else math.nan for n in names] + [math.nan]
    return msg


def test_a_joint_state_broadcasters_sample_is_a_good_state():
    t, q, v, e = joint_state_from_msg(_broadcaster_msg())
    assert t == pytest.approx(1.25, abs=1e-9)
    assert np.array_equal(q, Q) and np.array_equal(v, 2 * Q)
    assert e[1] == 3 * Q[1] and np.isnan(np.delete(e, 1)).all()
    t, q, v, e = joint_state_from_msg(_broadcaster_msg(effort=False))   # no effort at all
    assert np.array_equal(q, Q) and e.shape == (6,) and np.isnan(e).all()


def test_a_broadcasters_sample_still_needs_every_arm_joint_finite():
    msg = _broadcaster_msg()
    msg.name = [n if n != "joint_4" else "joint_9" for n in msg.name]
    with pytest.raises(MessageError) as exc:
        joint_state_from_msg(msg)
    assert exc.value.kind == "missing_names"
    msg = _broadcaster_msg()
    msg.velocity = [math.nan if n == "joint_3" else x for n, x in zip(msg.name, msg.velocity)]
    with pytest.raises(MessageError) as exc:
        joint_state_from_msg(msg)
    assert exc.value.kind == "non_finite"
    msg = _broadcaster_msg()
    msg.position = [math.nan if n == "gripper_joint" else x
                    for n, x in zip(msg.name, msg.position)]
    assert np.array_equal(joint_state_from_msg(msg)[1], Q)    # an ignored joint's NaN


def test_a_command_with_non_finite_position_or_velocity_is_malformed():
    for field in ("position", "velocity"):
        msg = effort_command_to_msg(1.0, Q)
        setattr(msg, field, [0.0, math.nan, 0.0, 0.0, 0.0, 0.0])
        with pytest.raises(MessageError) as exc:
            effort_command_from_msg(msg)
        assert exc.value.kind == "non_finite" and field in str(exc.value)
    msg = effort_command_to_msg(1.0, Q)
    msg.position = [0.0] * 6                      # finite ones are allowed (and ignored)
    assert np.array_equal(effort_command_from_msg(msg)[1], Q)


def test_effort_command_round_trip_and_clamp():
    t, tau, known = effort_command_from_msg(effort_command_to_msg(1.23, Q * 100))
    assert t == pytest.approx(1.23) and np.array_equal(tau, Q * 100) and known is None
    out, which = clamp_effort(np.array([200.0, 0, 0, 0, 0, -50.0]),
                              np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3]))
    assert out[0] == 97.6 and out[5] == -21.3 and which == [0, 5]


def test_effort_command_says_how_many_failures_it_accounts_for():
    # the two-hop lockstep: the sim applies an answer only if it knows every failure the
    # supervisor's verdict on that state reports
    for n in (0, 1, 2):
        assert effort_command_from_msg(effort_command_to_msg(0.5, Q, faults_known=n))[2] == n
    for bad in ("faults x", "faults -1"):
        msg = effort_command_to_msg(0.5, Q)
        msg.header.frame_id = bad
        with pytest.raises(MessageError) as exc:
            effort_command_from_msg(msg)
        assert exc.value.kind == "bad_command" and bad in str(exc.value)
    msg = effort_command_to_msg(0.5, Q)
    msg.header.frame_id = "base_link"             # another controller's: it does not say
    assert effort_command_from_msg(msg)[2] is None


def test_fault_message_fields():
    d = Detection(4, 2.51, -3.8e-3, 1e-3, "free_swinging")
    msg = fault_to_msg(d)
    assert msg.level == DiagnosticStatus.ERROR and msg.hardware_id == "joint_5"
    vals = {kv.key: kv.value for kv in msg.values}
    assert {"joint", "mode", "detected_at", "residual", "threshold"} <= set(vals)
    assert "restored" not in vals
    assert fault_from_msg(msg) == d                      # one record end to end
    assert {kv.key: kv.value for kv in fault_to_msg(d, restored=True).values}["restored"] == "true"
    bad = DiagnosticStatus(values=[])
    with pytest.raises(MessageError):
        fault_from_msg(bad)


def test_verdict_and_time():
    assert verdict_from_msg(verdict_to_msg(0.5)) == (0.5, [])
    both = [Detection(4, 2.51, mode="free_swinging"), Detection(0, 10.01, mode="torque_loss")]
    t, got = verdict_from_msg(verdict_to_msg(10.5, both))
    assert t == 10.5
    assert [(d.joint, d.time, d.mode) for d in got] == [(4, 2.51, "free_swinging"),
                                                        (0, 10.01, "torque_loss")]
    for bad in ("fault joint_5", "fault joint_9 free_swinging 1.0", "fault joint_5 x nan",
                "ok; fault"):
        with pytest.raises(MessageError):
            verdict_from_msg(Header(frame_id=bad))
    assert time_from_msg(time_to_msg(12345.678)) == pytest.approx(12345.678, abs=1e-9)


def test_controller_summary_round_trips_through_diagnostics(paper_run):
    """The node's /diagnostics values and the demo's reading of them are one mapping."""
    from ftc_core.controller import Phase
    from ftc_ros.mapping import kv, summary_from_values, summary_to_values
    s = paper_run.controller.summary()
    text = {k: kv(k, v).value for k, v in summary_to_values(s).items()}
    back = summary_from_values(text, events=s.events)
    assert back.phase is Phase.LANDED and back.label == s.label
    assert (back.failed, back.driving_joint, back.cycles) == (s.failed, s.driving_joint, s.cycles)
    assert back.landed_at == s.landed_at and back.t_phase1_end == s.t_phase1_end
    assert np.array_equal(back.q_desired, s.q_desired)
    assert back.replan.success and back.replan.coupling.a2bar == s.replan.coupling.a2bar
    # the coupling identified on line, and the viscous decay, reach /diagnostics and back
    assert s.identified is not None and s.identified_beta is not None
    assert back.identified.a2bar == s.identified.a2bar
    assert back.identified.qB_offset == s.identified.qB_offset
    assert back.identified.ratio == s.identified.ratio
    assert back.identified_beta == s.identified_beta
    with pytest.raises(MessageError):
        summary_from_values({"phase": "dancing"})


def test_a_sim_state_says_how_its_step_was_driven():
    from ftc_ros.mapping import step_info_from_msg
    z = np.zeros(6)
    assert step_info_from_msg(joint_state_to_msg(1.0, z, z, z)) == (False, None)
    assert step_info_from_msg(joint_state_to_msg(1.0, z, z, z, braked=True)) == (True, None)
    assert step_info_from_msg(joint_state_to_msg(1.0, z, z, z, command_step=97)) == (False, 97)
    m = joint_state_to_msg(1.0, z, z, z)
    m.header.frame_id = "cmd x"                      # another publisher's frame: not known
    assert step_info_from_msg(m) == (False, None)
