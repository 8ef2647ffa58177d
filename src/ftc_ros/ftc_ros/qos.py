"""QoS chosen on purpose, one place for all nodes.

* STATE / COMMAND / VERDICT: reliable + volatile, depth 200 -- lockstep must not lose a step,
  and a late joiner must not be handed stale control data.
* FAULT: reliable + transient_local, depth 4 -- a late joiner (a restarted controller)
  still learns of every failure (a second one during the recovery, too).
* CLOCK: reliable, depth 1 (compatible with rclpy's best-effort /clock subscription).
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
COMMAND = STATE
VERDICT = STATE
FAULT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=4,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

TOPIC_STATE = "/joint_states"
TOPIC_TRUTH = "/ftc/sim/ground_truth"   # the true state, published when the sensors are noisy
TOPIC_COMMAND = "/ftc/effort_command"
TOPIC_FAULT = "/ftc/fault"
TOPIC_VERDICT = "/ftc/supervisor/step"
TOPIC_DIAGNOSTICS = "/diagnostics"
TOPIC_CLOCK = "/clock"
SERVICE_REPLAN = "/ftc_controller/replan"
SERVICE_BRAKES = "/ftc_sim/brakes"
