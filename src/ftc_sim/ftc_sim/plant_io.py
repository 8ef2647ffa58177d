"""What both of ftc_sim's plants (its own, sim_node; a ros2_control stack, stack_node) share."""

from __future__ import annotations

from std_msgs.msg import String

from ftc_ros import qos

# realtime: steps one tick runs at most (0.1 s of sim time at 10 ms)
MAX_CATCHUP = 10


def latch_description(node, urdf_path: str):
    """The arm's URDF, latched (robot_state_publisher's /robot_description): RViz, Foxglove
    and the bags draw the arm from it."""
    pub = node.create_publisher(String, qos.TOPIC_ROBOT_DESCRIPTION, qos.ROBOT_DESCRIPTION)
    with open(urdf_path, encoding="utf-8") as fh:
        pub.publish(String(data=fh.read()))
    return pub
