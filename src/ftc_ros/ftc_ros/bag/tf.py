"""The arm in a bag: /tf and /tf_static as robot_state_publisher would publish them.

Computed from the bag's own ``/robot_description`` (the URDF text the sim publishes) and its
``/joint_states``: every moving URDF joint gives one parent-link -> child-link transform per
state, stamped with the state's stamp; every fixed joint one transform on /tf_static.
``tf2_msgs`` is in no PyPI wheel: its ``.msg`` text ships with ftc_ros (``bag/msg/``) and the
messages are serialized with mcap_ros2's CDR serializer.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from typing import Iterable, Sequence

import numpy as np
import pinocchio as pin

TF_TYPE = "tf2_msgs/msg/TFMessage"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_ROBOT_DESCRIPTION = "/robot_description"


@dataclasses.dataclass(frozen=True)
class Transform:
    parent: str
    child: str
    translation: np.ndarray      # 3
    rotation: np.ndarray         # quaternion x, y, z, w


class TfModel:
    """The URDF's link tree as a Pinocchio model: link poses at a joint configuration."""

    def __init__(self, urdf_xml: str) -> None:
        self.model = pin.buildModelFromXML(urdf_xml)
        self.data = self.model.createData()
        root = ET.fromstring(urdf_xml)
        self.joints = [(j.get("name"), j.get("type"), j.find("parent").get("link"),
                        j.find("child").get("link")) for j in root.findall("joint")]
        self.moving = [(n, p, c) for n, t, p, c in self.joints if t != "fixed"]
        self.fixed = [(n, p, c) for n, t, p, c in self.joints if t == "fixed"]
        children = {c for *_, c in self.joints}
        links = [link.get("name") for link in root.findall("link")]
        self.root = next((n for n in links if n not in children), links[0] if links else "")
        self._frame = {f.name: i for i, f in enumerate(self.model.frames)
                       if f.type == pin.FrameType.BODY}
        self._q0 = pin.neutral(self.model)
        self._static = self._relative(self.fixed, self._q0)    # the same at every state

    def _q(self, names: Sequence[str], q: Sequence[float]) -> np.ndarray:
        out = self._q0.copy()
        for name, x in zip(names, q):
            if not self.model.existJointName(name):
                continue
            jm = self.model.joints[self.model.getJointId(name)]
            if jm.nq == 1:
                out[jm.idx_q] = x
            elif jm.nq == 2:                      # continuous joint: (cos, sin)
                out[jm.idx_q:jm.idx_q + 2] = (np.cos(x), np.sin(x))
        return out

    def _relative(self, pairs, q: np.ndarray) -> list[Transform]:
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        out = []
        for _, parent, child in pairs:
            T = oMf[self._frame[parent]].actInv(oMf[self._frame[child]])
            quat = pin.Quaternion(T.rotation)
            out.append(Transform(parent, child, T.translation.copy(),
                                 np.array([quat.x, quat.y, quat.z, quat.w])))
        return out

    def transforms(self, names: Sequence[str], q: Sequence[float]) -> list[Transform]:
        """The moving joints' transforms at the state (names, q)."""
        return self._relative(self.moving, self._q(names, q))

    def static_transforms(self) -> list[Transform]:
        """The fixed joints' transforms (they do not depend on q)."""
        return list(self._static)


def tf_message(stamp_ns: int, transforms: Iterable[Transform]) -> dict:
    """A tf2_msgs/TFMessage as the dict mcap_ros2's serializer takes."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"transforms": [
        {"header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": t.parent},
         "child_frame_id": t.child,
         "transform": {"translation": dict(zip("xyz", map(float, t.translation))),
                       "rotation": dict(zip("xyzw", map(float, t.rotation)))}}
        for t in transforms]}


def tf_encoder():
    """(schema text, encode(dict) -> CDR bytes) for tf2_msgs/msg/TFMessage."""
    from mcap_ros2._dynamic import serialize_dynamic

    from .schema import ros2msg_schema
    text = ros2msg_schema(TF_TYPE)
    return text, serialize_dynamic(TF_TYPE, text)[TF_TYPE]
