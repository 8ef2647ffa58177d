"""What rosbag2's MCAP storage writes for a type: ros2msg schema text and the QoS YAML.

The schema is the type's ``.msg`` text followed by every dependency, each after a line of
80 '=' and ``MSG: pkg/Type`` -- read from the ``.msg`` files the interface packages install
under ``<prefix>/share/<pkg>/msg/`` (the ament index gives the prefix).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import re

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
              "int32", "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80
SHIPPED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "msg")


class SchemaError(LookupError):
    pass


def _share_dirs() -> list[str]:
    """Where interface packages install their .msg files: every AMENT_PREFIX_PATH prefix,
    then this interpreter's own prefix (the PyPI ros-jazzy-* wheels install into the venv's
    share/, and the nodes run without the variable), then the prefix the package's Python
    module was installed under (a colcon or /opt/ros tree)."""
    import sys
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    dirs = []
    for prefix in prefixes:
        d = os.path.join(prefix, "share")
        if d not in dirs:
            dirs.append(d)
    return dirs


def _module_share(pkg: str) -> str | None:
    """<prefix>/share for the prefix that holds the Python module of ``pkg``
    (<prefix>/lib/pythonX.Y/site-packages/<pkg>)."""
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin:
        return None
    d = os.path.dirname(spec.origin)
    for _ in range(5):
        d = os.path.dirname(d)
        if os.path.isdir(os.path.join(d, "share", pkg)):
            return os.path.join(d, "share")
    return None


def _find(pkg: str, name: str, ext: str) -> str:
    dirs = _share_dirs()
    extra = _module_share(pkg)
    if extra and extra not in dirs:
        dirs.append(extra)
    # last: the definitions ftc ships for types no PyPI wheel has (tf2_msgs/TFMessage)
    dirs.append(SHIPPED)
    for share in dirs:
        path = os.path.join(share, pkg, "msg", f"{name}.{ext}")
        if os.path.exists(path):
            return path
    raise SchemaError(f"{pkg}/msg/{name}.{ext} not found under {', '.join(dirs)} "
                      "(set AMENT_PREFIX_PATH to the prefix of the interface packages)")


def msg_text(type_name: str) -> str:
    pkg, _, name = type_name.split("/")
    with open(_find(pkg, name, "msg"), encoding="utf-8") as fh:
        return fh.read()


def _deps(text: str, pkg: str) -> list[str]:
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        ftype = line.split()[0]
        if "=" in line.split()[1] if len(line.split()) > 1 else False:
            continue  # a constant
        base = re.sub(r"(\[.*\]|<=\d+)$", "", ftype)
        base = re.sub(r"<=\d+", "", base)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            full = "std_msgs/msg/Header"
        elif "/" in base:
            p, n = base.split("/")[0], base.split("/")[-1]
            full = f"{p}/msg/{n}"
        else:
            full = f"{pkg}/msg/{base}"
        out.append(full)
    return out


def ros2msg_schema(type_name: str) -> str:
    """The full definition with dependencies, as rosbag2 stores it (encoding ros2msg)."""
    text = msg_text(type_name)
    parts = [text.rstrip("\n") + "\n"]
    seen = {type_name}
    queue = _deps(text, type_name.split("/")[0])
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dtext = msg_text(dep)
        pkg, _, name = dep.split("/")
        parts.append(f"{SEPARATOR}\nMSG: {pkg}/{name}\n{dtext.rstrip(chr(10))}\n")
        queue.extend(_deps(dtext, pkg))
    return "".join(parts)


def type_hash(type_name: str) -> str:
    """RIHS01 type hash from the installed type description (.json), '' if unknown."""
    pkg, _, name = type_name.split("/")
    try:
        with open(_find(pkg, name, "json"), encoding="utf-8") as fh:
            for h in json.load(fh).get("type_hashes", []):
                if h.get("type_name") == type_name:
                    return h.get("hash_string", "")
    except (SchemaError, ValueError, OSError):
        pass
    return ""


def message_class(type_name: str):
    """'sensor_msgs/msg/JointState' -> the Python class."""
    try:
        pkg, kind, name = type_name.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise SchemaError(f"message type {type_name!r} is not available") from None


def stamp_field(type_name: str) -> bool:
    """True if the first field is a std_msgs/Header or builtin_interfaces/Time (a stamp)."""
    for line in msg_text(type_name).splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            first = line.split()[0]
            return first in ("std_msgs/Header", "Header", "builtin_interfaces/Time")
    return False


_INF_SEC, _INF_NSEC = 9223372036, 854775807
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
               5: "best_available"}


def _duration(d) -> tuple[int, int]:
    ns = getattr(d, "nanoseconds", None)
    if ns is None or ns <= 0 or ns >= 2**63 - 1:
        return _INF_SEC, _INF_NSEC
    return ns // 1_000_000_000, ns % 1_000_000_000


def qos_yaml(profiles) -> str:
    """offered_qos_profiles in rosbag2 (Jazzy) YAML: a list of profiles, policy names as text."""
    lines = []
    for q in profiles:
        dl, ls, ll = _duration(q.deadline), _duration(q.lifespan), _duration(q.liveliness_lease_duration)
        lines += [f"- history: {_HISTORY.get(int(q.history), 'unknown')}",
                  f"  depth: {int(q.depth)}",
                  f"  reliability: {_RELIABILITY.get(int(q.reliability), 'unknown')}",
                  f"  durability: {_DURABILITY.get(int(q.durability), 'unknown')}",
                  "  deadline:", f"    sec: {dl[0]}", f"    nsec: {dl[1]}",
                  "  lifespan:", f"    sec: {ls[0]}", f"    nsec: {ls[1]}",
                  f"  liveliness: {_LIVELINESS.get(int(q.liveliness), 'unknown')}",
                  "  liveliness_lease_duration:", f"    sec: {ll[0]}", f"    nsec: {ll[1]}",
                  f"  avoid_ros_namespace_conventions: "
                  f"{'true' if q.avoid_ros_namespace_conventions else 'false'}"]
    return "\n".join(lines) + ("\n" if lines else "")


def qos_from_yaml(text: str):
    """A QoSProfile for replay from offered_qos_profiles (first profile; defaults otherwise)."""
    import yaml
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
    try:
        items = yaml.safe_load(text) or []
        first = items[0] if items else {}
    except (yaml.YAMLError, IndexError, TypeError):
        first = {}
    rel = first.get("reliability", "reliable")
    dur = first.get("durability", "volatile")
    depth = int(first.get("depth", 10) or 10)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(depth, 1),
        reliability=ReliabilityPolicy.BEST_EFFORT if rel in ("best_effort", 2) else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if dur in ("transient_local", 1) else DurabilityPolicy.VOLATILE)
