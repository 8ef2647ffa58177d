"""What both of ftc_sim's plants (its own, sim_node; a ros2_control stack, stack_node) share."""

from __future__ import annotations

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from ftc_ros import qos

# realtime: steps one tick runs at most (0.1 s of sim time at 10 ms)
MAX_CATCHUP = 10


def slip_steps(due: int, hold: float, h: float) -> int:
    """Of ``due`` steps a realtime tick finds due, those the clock slips by instead of
    running (0 when it runs them all).  Steps run late hold the last command: up to ``hold``
    seconds of them (what a command is good for) are caught up.  Past that the sim itself
    has stalled (a blocked publish, the machine), which a real arm does not: the missed
    steps run on one command with no feedback over them would put on the arm what no
    controller commanded, so the world waits instead -- the clock slips to one step due."""
    return due - 1 if due - 1 > max(1, int(round(hold / h))) else 0


def latch_description(node, urdf_path: str):
    """The arm's URDF, latched (robot_state_publisher's /robot_description): RViz, Foxglove
    and the bags draw the arm from it."""
    pub = node.create_publisher(String, qos.TOPIC_ROBOT_DESCRIPTION, qos.ROBOT_DESCRIPTION)
    with open(urdf_path, encoding="utf-8") as fh:
        pub.publish(String(data=fh.read()))
    return pub


def composed_recorder(p, tapped=(qos.TOPIC_STATE, qos.TOPIC_TRUTH, qos.TOPIC_CLOCK,
                                 qos.TOPIC_COMMAND, qos.TOPIC_VERDICT), offered=None):
    """ftc_record's node for ``sim.record``, to run in the sim's process: the same bag, with
    the run's parameters in it; a path that cannot be written is a configuration error.
    ``tapped``: the topics the sim hands over itself (ftc_ros.bag.recorder.RecorderNode)."""
    from ftc_ros.bag.recorder import RecorderNode, output_problem
    path = p["sim.record"]
    problem = output_problem(path)
    if problem:
        raise ValueError(f"sim.record: {problem}")
    return RecorderNode(path, [], dict(p), tapped=tapped, offered=offered)


def send(pub, msg, rec) -> None:
    """Publish a message or its bytes; with a composed recorder ``rec`` (sim.record)
    serialized once, the same bytes to DDS and the bag (a message published as such costs
    ~3 us less)."""
    if rec is None:
        pub.publish(msg)
        return
    data = msg if isinstance(msg, bytes) else serialize_message(msg)
    pub.publish(data)
    rec.tap(pub.topic_name, data)
