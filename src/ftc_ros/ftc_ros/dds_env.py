"""The middleware environment of every ftc process (no rclpy import: the process starters
use it before any node exists).

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: DDS never leaves loopback.  With it,
  rmw_fastrtps (Jazzy) configures the transports itself -- shared memory plus UDP on
  loopback -- and ignores ``FASTDDS_BUILTIN_TRANSPORTS``.
* ``FASTRTPS_DEFAULT_PROFILES_FILE``: ftc's Fast DDS profile (``fastdds_profile.xml``: reliable
  writers heartbeat every 100 ms, not 3 s, so a lockstep start does not wait seconds for the
  acknowledgement of step 0).

Both are defaults: a value already in the environment wins.
"""

from __future__ import annotations

import os
import random
from typing import MutableMapping

PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fastdds_profile.xml")


def dds_defaults(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", PROFILE)
    return env


def watcher_env(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """A process that starts nodes and watches them itself (a test session, a bench):
    loopback only whatever the shell says, ftc's middleware defaults, and a domain id of
    its own unless one is set (the runs it starts count up from it)."""
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    dds_defaults(env)
    env.setdefault("ROS_DOMAIN_ID", str(random.randint(110, 200)))
    return env


RESTART_PARTICIPANT_ID = 31


def restart_profile(directory: str, participant_id: int = RESTART_PARTICIPANT_ID) -> str:
    """[path] ftc's profile with a fixed participant id, written to ``directory``: for a
    node started again after it was killed.  Fast DDS gives the new process the dead one's
    id, hence its shared-memory port, which the processes that ran beside it still hold open
    as it was (eProsima/Fast-DDS#5053): the new node is matched and receives nothing.  With
    an id no live process has, it listens on a port of its own.  Below 32, the ids rmw_fastrtps
    announces to on loopback, so it is also found by the processes started after it."""
    with open(PROFILE) as f:
        text = f.read()
    participant = (f'  <participant profile_name="ftc_restarted" is_default_profile="true">\n'
                   f'    <rtps><participantID>{participant_id:d}</participantID></rtps>\n'
                   f'  </participant>\n')
    path = os.path.join(directory, f"fastdds_profile_id{participant_id:d}.xml")
    with open(path, "w") as f:
        f.write(text.replace("</profiles>", participant + "</profiles>"))
    return path
