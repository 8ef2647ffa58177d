"""Where an arm's description comes from: ``robot.urdf`` and ``robot.tool_frame``.

``robot.urdf`` is one of

* a built-in name: ``puma600`` (the paper's arm, shipped with ftc_core);
* an example-robot-data name: ``ur3``, ``ur5``, ``ur10``, ``panda`` (the ``example-robot-data``
  wheel on PyPI, ~130 MB, which ``make setup`` installs);
* ``package://<pkg>/<path>``: looked up in example-robot-data's ``robots/`` and in
  ``<prefix>/share`` of every ``AMENT_PREFIX_PATH`` entry (as ROS resolves it);
* a file path.

The arm ftc controls is the serial chain from the URDF's root to ``robot.tool_frame``; every
joint off that chain (a Panda's fingers) is locked at zero.  Every joint on it must be a
bounded revolute joint (the method is stated for revolute arms).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import os
import pathlib
import site
import sys

import numpy as np
import pinocchio as pin

BUILTIN_PUMA = str(importlib.resources.files("ftc_core") / "data" / "puma600.urdf")

# name -> (path inside example-robot-data's robots/, default tool frame)
EXAMPLE_ROBOTS: dict[str, tuple[str, str]] = {
    "ur3": ("ur_description/urdf/ur3_robot.urdf", "tool0"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link8"),
}
BUILTIN: dict[str, tuple[str, str]] = {"puma600": (BUILTIN_PUMA, "dh_frame_6")}

REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


class DescriptionError(ValueError):
    """A robot description ftc cannot use; the message says what was found and what to do."""

    def __init__(self, param: str, message: str) -> None:
        super().__init__(message)
        self.param = param


def example_robot_data_dir() -> pathlib.Path | None:
    """``.../cmeel.prefix/share/example-robot-data/robots`` of the installed wheel, if any."""
    roots = list(sys.path)
    try:
        roots += site.getsitepackages()
    except AttributeError:          # virtualenv's old site module
        pass
    for r in roots:
        d = pathlib.Path(r) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    return None


def _package_roots() -> list[pathlib.Path]:
    """Where package://<pkg>/... lives: example-robot-data's robots/ (package://ur_description/
    ...), its share/ (its meshes are package://example-robot-data/robots/...) and <prefix>/share
    of every AMENT_PREFIX_PATH entry."""
    out = []
    erd = example_robot_data_dir()
    if erd is not None:
        out += [erd, erd.parent.parent]        # .../robots, .../cmeel.prefix/share
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(pathlib.Path(prefix) / "share")
    return out


def resolve_package_uri(uri: str) -> str | None:
    """The file a URDF's ``package://pkg/path`` (a mesh) names, or None: only files inside
    a share directory, so a client cannot make a server read anything else."""
    if not uri.startswith("package://"):
        return None
    rel = uri[len("package://"):]
    for root in _package_roots():
        cand = (root / rel).resolve()
        if root.resolve() in cand.parents and cand.is_file():
            return str(cand)
    return None


def resolve(urdf: str) -> tuple[str, str]:
    """(URDF file path, default tool frame) for a ``robot.urdf`` value."""
    spec = urdf.strip()
    if spec in BUILTIN:
        return BUILTIN[spec]
    if spec in EXAMPLE_ROBOTS:
        rel, tool = EXAMPLE_ROBOTS[spec]
        erd = example_robot_data_dir()
        if erd is None:
            raise DescriptionError(
                "robot.urdf", f"{spec!r} comes from the example-robot-data wheel, which is not "
                "installed: pip install example-robot-data (make setup does)")
        return str(erd / rel), tool
    if spec.startswith("package://"):
        pkg_path = spec[len("package://"):]
        tried = []
        for root in _package_roots():
            cand = root / pkg_path
            tried.append(str(cand))
            if cand.is_file():
                return str(cand), ""
        raise DescriptionError("robot.urdf", f"{spec} not found (looked in "
                               f"{', '.join(tried) or 'no package roots'})")
    if os.path.isfile(spec):
        return os.path.abspath(spec), ""
    known = ", ".join(list(BUILTIN) + list(EXAMPLE_ROBOTS))
    raise DescriptionError("robot.urdf", f"{spec!r} is neither a known arm ({known}), a "
                           "package:// URI nor an existing file")


@dataclasses.dataclass(frozen=True)
class ArmModel:
    """The arm's chain as a Pinocchio model (joints 1..n are the arm's, base to tool)."""

    model: pin.Model
    name: str
    urdf_path: str
    tool_frame: str
    joint_names: tuple[str, ...]
    local_axes: np.ndarray      # n x 3: each joint's rotation axis in its own frame
    locked: tuple[str, ...]     # joints of the URDF off the chain, locked at 0


def _local_axes(model: pin.Model) -> np.ndarray:
    """Each joint's axis in its own frame, from its motion subspace at q = 0."""
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    out = np.zeros((model.nv, 3))
    for j in range(1, model.njoints):
        J = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL)
        out[j - 1] = J[3:, model.joints[j].idx_v]
    return out


@functools.lru_cache(maxsize=16)
def load_arm(urdf: str = "puma600", tool_frame: str = "") -> ArmModel:
    """The arm of ``robot.urdf`` / ``robot.tool_frame`` (cached: the model is immutable;
    every user takes its own copy or data).  Raises :class:`DescriptionError`."""
    path, default_tool = resolve(urdf)
    tool = tool_frame.strip() or default_tool
    try:
        full = pin.buildModelFromUrdf(path)
    except (RuntimeError, ValueError) as exc:
        raise DescriptionError("robot.urdf", f"{path} is not a URDF Pinocchio can read: {exc}")
    if not tool:
        # no tool frame named: the child link of the URDF's last joint
        tool = full.frames[max(i for i, f in enumerate(full.frames)
                               if f.type == pin.FrameType.BODY)].name
    if not full.existFrame(tool):
        bodies = [f.name for f in full.frames if f.type == pin.FrameType.BODY]
        raise DescriptionError("robot.tool_frame", f"no frame {tool!r} in {path} (links: "
                               f"{', '.join(bodies[:30])})")
    parent = full.frames[full.getFrameId(tool)].parentJoint
    chain = set(full.supports[parent]) - {0}
    lock = [j for j in range(1, full.njoints) if j not in chain]
    model = full
    if lock:
        model = pin.buildReducedModel(full, lock, pin.neutral(full))
    bad = [(model.names[j], model.joints[j].shortname()) for j in range(1, model.njoints)
           if model.joints[j].shortname() not in REVOLUTE]
    if bad:
        kinds = ", ".join(f"{n} ({'continuous' if 'RUB' in k or 'Unbounded' in k else k})"
                          for n, k in bad)
        raise DescriptionError("robot.urdf", f"{path}: ftc needs bounded revolute joints on the "
                               f"chain to {tool}; found {kinds} (give continuous joints limits)")
    if model.nv < 1:
        raise DescriptionError("robot.tool_frame", f"{tool} is not moved by any joint")
    return ArmModel(model=model, name=full.name or pathlib.Path(path).stem, urdf_path=path,
                    tool_frame=tool, joint_names=tuple(model.names[1:]),
                    local_axes=_local_axes(model),
                    locked=tuple(full.names[j] for j in lock))
