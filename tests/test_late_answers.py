"""A plant that does not say which command it applied (a ros2_control stack), and answers
that come late: the supervisor must not read the torque the plant held meanwhile as a
failure.

The test is the plant and the controller.  The arm (ftc's SimulatedArm, no fault) is run
ahead of time as a stack runs it: each cycle the state goes out, then the arm is integrated
under the newest answer delivered -- the answer to the state before, except that the
answers to ten states early in the motion come only after the tenth (a controller's
100 ms step), so the plant holds an older one for ten cycles.  The states and
answers are then sent to a live supervisor in the order the plant's side saw them."""

from __future__ import annotations

import numpy as np
import pytest

from ftc_core import build
from ftc_core.params import load
from ftc_ros import qos
from ftc_ros.mapping import broadcaster_state_to_msg, effort_command_to_msg
from ros_graph import CONFIG, Graph

LATE_FROM, LATE = 20, 10        # the answers to states 20..29 come after state 29
STEPS = 120


def _run_as_a_stack(p):
    """(states, answers) of the arm driven by ftc's controller through a stack, with the
    late answers held back from the plant."""
    arm, ctrl = build.simulated_arm(p), build.controller(p, build.model_robot(p))
    states, answers = [], []
    for k in range(STEPS):
        m = arm.measure()
        states.append((m.t, m.q.copy(), m.v.copy()))
        answers.append(ctrl.step(m.t, m.q, m.v))
        # over [t_k, t_k+1] the newest answer delivered before cycle k: the one to k - 1,
        # or, while the late ones are on their way, the last before them
        j = LATE_FROM - 1 if LATE_FROM < k < LATE_FROM + LATE else k - 1
        arm.step(answers[j] if j >= 0 else np.zeros(arm.robot.nv))
    return states, answers


@pytest.mark.realtime
def test_answers_that_came_late_are_not_a_failure(tmp_path):
    over = {"sim.mode": "realtime", "fault.joint": 0, "control.command_delay": 1}
    p = load(CONFIG).updated(over)
    states, answers = _run_as_a_stack(p)
    # the torques the plant held and the ones it would have had differ by far more than
    # the thresholds: judged with the answers to the last states alone, joint_3 read as a
    # torque_loss at 0.29 s
    jump = np.abs(answers[LATE_FROM + LATE - 1] - answers[LATE_FROM - 1])
    assert np.any(jump > np.array(p["detector.thresholds"])), jump
    # (the monitor reads faults and diagnostics only: the states are this test's own)
    g = Graph(tmp_path, over, which=(("ftc_supervisor_node", "ftc_supervisor"),),
              streams=("fault", "diag"))
    try:
        import rclpy
        from sensor_msgs.msg import JointState
        plant = rclpy.create_node("ftc_sim", context=g.context)
        controller = rclpy.create_node("ftc_controller", context=g.context)
        for n in (plant, controller):
            g.mon.executor.add_node(n)
        pub_state = plant.create_publisher(JointState, qos.TOPIC_STATE, qos.BROADCASTER_STATE)
        pub_cmd = controller.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        assert g.mon.spin_until(lambda: pub_state.get_subscription_count() >= 1
                                and pub_cmd.get_subscription_count() >= 1, 30), g.logs()
        g.mon.spin_until(lambda: False, 1.0)       # the supervisor's side of the match
        from std_msgs.msg import Header
        verdicts: list = []
        plant.create_subscription(Header, qos.TOPIC_VERDICT, verdicts.append, qos.VERDICT)
        names = build.joint_names(p)

        def send_answer(j):
            pub_cmd.publish(effort_command_to_msg(states[j][0], answers[j], names=names))

        for k, (t, q, v) in enumerate(states):
            pub_state.publish(broadcaster_state_to_msg(t, q, v, names))
            g.mon.spin_until(lambda: False, 0.004)
            if LATE_FROM <= k < LATE_FROM + LATE - 1:
                pass                               # held back ...
            elif k == LATE_FROM + LATE - 1:
                for j in range(LATE_FROM, k + 1):  # ... and sent in a burst
                    send_answer(j)
            else:
                send_answer(k)
            g.mon.spin_until(lambda: False, 0.006)
        # every state judged but the last (its answer is the last message)
        assert g.mon.spin_until(lambda: len(verdicts) >= STEPS - 1, 10), (len(verdicts),
                                                                          g.logs())
        g.mon.spin_until(lambda: False, 1.5)      # the heartbeat after it
        sup = dict(g.mon.diag["ftc_supervisor"])
    finally:
        codes = g.close()
    assert codes["ftc_supervisor"] == 0 and "Traceback" not in g.logs()
    assert not g.mon.faults and sup.get("fault") == "none", (g.mon.faults, sup)
