"""QoS chosen on purpose, one place for all nodes.

* STATE / COMMAND / VERDICT: reliable -- lockstep must not lose a step.  The writers offer
  transient_local with depth 2000 and the nodes read volatile with depth 200 (READER): a
  late joiner among the nodes is never handed stale control data, while an observer that
  asks for transient_local (a recorder, a monitor) gets the last 2000 samples of what it
  matched too late to see.  2000 steps are 3-4 s of a lockstep run at its steady rate,
  more than the ~1 s a recorder started by hand before the nodes can take to be
  discovered by the sim.
* FAULT: reliable + transient_local, depth 4 -- a late joiner (a restarted controller)
  still learns of every failure (a second one during the recovery, too).
* RUN_ORIGIN: reliable + transient_local, depth 1 -- the stack's time of the run's t = 0
  (interface.time_origin first_state), latched by the controller and the supervisor alike,
  so either one restarted takes the other's.
* CLOCK: reliable, depth 1 (compatible with rclpy's best-effort /clock subscription).
* ROBOT_DESCRIPTION: reliable + transient_local, depth 1 -- the URDF, latched, as
  robot_state_publisher offers it (RViz, Foxglove and the recorder read it late).
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMAND = STATE
VERDICT = STATE
READER = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
FAULT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=4,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
RUN_ORIGIN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# ros2_control's forward_command_controller subscribes with SystemDefaultsQoS: reliable,
# volatile, depth 10; a command is meant for now, never for a late joiner
ROS2_CONTROL_COMMAND = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.VOLATILE)
# joint_state_broadcaster's publisher: SystemDefaultsQoS too (a transient_local reader, a
# recorder's, does not match it)
BROADCASTER_STATE = ROS2_CONTROL_COMMAND
ROBOT_DESCRIPTION = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)


def satisfies(offered: QoSProfile, requested: QoSProfile) -> bool:
    """A writer offering ``offered`` matches a reader requesting ``requested`` (in the two
    policies an observer adapts: reliability and durability)."""
    if (requested.reliability == ReliabilityPolicy.RELIABLE
            and offered.reliability != ReliabilityPolicy.RELIABLE):
        return False
    return not (requested.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and offered.durability != DurabilityPolicy.TRANSIENT_LOCAL)


def observer(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """What an observer (a recorder, a monitor) asks of a topic so that every one of its
    writers matches: reliable and transient_local where they all offer it (as rosbag2
    adapts its QoS), with its own history depth."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def mismatched(node, topic: str, requested: QoSProfile, seen: dict) -> list | None:
    """The QoS every publisher of ``topic`` offers, where one of them (joint_state_
    broadcaster's volatile /joint_states, a best-effort writer) offers less than an observer
    subscribed before they came had ``requested``: no sample of theirs would reach it, so it
    subscribes again with :func:`observer` of these.  None while nothing changed (the
    publisher count, kept in ``seen``, is what is watched)."""
    n = node.count_publishers(topic)
    if n == seen.get(topic):
        return None
    seen[topic] = n
    offered = [i.qos_profile for i in node.get_publishers_info_by_topic(topic)]
    if offered and not all(satisfies(o, requested) for o in offered):
        return offered
    return None


TOPIC_STATE = "/joint_states"
TOPIC_TRUTH = "/ftc/sim/ground_truth"   # the true state, published when the sensors are noisy
TOPIC_COMMAND = "/ftc/effort_command"
# an effort controller's commands (interface.commands ros2_control; interface.command_topic)
TOPIC_ROS2_CONTROL_COMMAND = "/effort_controller/commands"
TOPIC_FAULT = "/ftc/fault"
TOPIC_VERDICT = "/ftc/supervisor/step"
TOPIC_DIAGNOSTICS = "/diagnostics"
TOPIC_RUN_ORIGIN = "/ftc/run_origin"
TOPIC_CLOCK = "/clock"
TOPIC_ROBOT_DESCRIPTION = "/robot_description"
SERVICE_REPLAN = "/ftc_controller/replan"
SERVICE_BRAKES = "/ftc_sim/brakes"

# The interface table: what each node publishes, reads, serves and calls (besides /rosout,
# /parameter_events and its parameter services).  The stray-publisher guard, the SROS2 policy
# (tools/sros2_policy.py) and a test of the running graph are all checked against it.
INTERFACES: dict[str, dict[str, tuple[str, ...]]] = {
    "ftc_sim": {"publish": (TOPIC_STATE, TOPIC_TRUTH, TOPIC_CLOCK, TOPIC_DIAGNOSTICS,
                            TOPIC_ROBOT_DESCRIPTION),
                "subscribe": (TOPIC_COMMAND, TOPIC_ROS2_CONTROL_COMMAND, TOPIC_VERDICT),
                "reply": (SERVICE_BRAKES,), "request": ()},
    "ftc_controller": {"publish": (TOPIC_COMMAND, TOPIC_ROS2_CONTROL_COMMAND, TOPIC_DIAGNOSTICS,
                                   TOPIC_RUN_ORIGIN),
                       "subscribe": (TOPIC_STATE, TOPIC_VERDICT, TOPIC_FAULT, TOPIC_CLOCK,
                                     TOPIC_RUN_ORIGIN),
                       "reply": (SERVICE_REPLAN,), "request": (SERVICE_BRAKES,)},
    "ftc_supervisor": {"publish": (TOPIC_VERDICT, TOPIC_FAULT, TOPIC_DIAGNOSTICS,
                                   TOPIC_RUN_ORIGIN),
                       "subscribe": (TOPIC_STATE, TOPIC_COMMAND, TOPIC_ROS2_CONTROL_COMMAND,
                                     TOPIC_FAULT, TOPIC_CLOCK, TOPIC_RUN_ORIGIN),
                       "reply": (), "request": (SERVICE_REPLAN,)},
}
