"""Declare ftc's parameter table on a node (typed, described) and read it back checked."""

from __future__ import annotations

from typing import Any, Sequence

import yaml

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ftc_core.params import (SPECS, SPEC_BY_NAME, ParameterError, Params, check_consistency,
                             coerce, read_params_file)

_TYPES = {"double": ParameterType.PARAMETER_DOUBLE, "int": ParameterType.PARAMETER_INTEGER,
          "bool": ParameterType.PARAMETER_BOOL, "string": ParameterType.PARAMETER_STRING,
          "double[]": ParameterType.PARAMETER_DOUBLE_ARRAY,
          "string[]": ParameterType.PARAMETER_STRING_ARRAY}


def declare_all(node: Node, runtime: tuple[str, ...] = ()) -> Params:
    """Declare every ftc parameter; returns the checked values (raises ParameterError).

    ``runtime`` names the parameters that may change while running; others are read-only.
    """
    values: dict[str, Any] = {}
    for s in SPECS:
        desc = ParameterDescriptor(description=s.description, type=_TYPES[s.kind],
                                   read_only=s.name not in runtime)
        # an empty list says no type to rclpy: declared by type, unset means the default
        default = Parameter.Type.STRING_ARRAY if s.kind == "string[]" and not s.default \
            else s.default
        try:
            p = node.declare_parameter(s.name, default, desc)
        except InvalidParameterTypeException as exc:
            raise ParameterError(s.name, f"expected {s.kind}: {exc}") from None
        except ParameterException as exc:
            raise ParameterError(s.name, str(exc)) from None
        values[s.name] = s.default if p.value is None else p.value
    return Params.defaults().updated(values)


def runtime_validator(node: Node, current: Params, on_change=None):
    """An on-set-parameters callback: check the new values, keep the old ones if bad."""

    def callback(params) -> SetParametersResult:
        new = dict(current)
        try:
            for prm in params:
                if prm.name == "use_sim_time":
                    continue
                spec = SPEC_BY_NAME.get(prm.name)
                if spec is None:
                    continue
                new[prm.name] = coerce(spec, prm.value)
            check_consistency(new)
            if on_change is not None:
                on_change(new)
        except (ParameterError, ValueError) as exc:
            node.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        current.update(new)
        return SetParametersResult(successful=True)

    return callback


def value_from_ros_args(argv: Sequence[str], name: str, node_name: str, default: Any) -> Any:
    """A parameter's value as the ROS arguments in ``argv`` give it to node ``node_name``
    (``--params-file F`` for /** or that node, ``-p``/``--param name:=value``; the last one
    given wins), before any node exists: what a process must know to choose which node to
    build.  Values from -p are YAML, as rcl reads them."""
    value = default
    args = list(argv)
    if "--ros-args" not in args:
        return value
    i = args.index("--ros-args") + 1
    while i < len(args):
        a = args[i]
        if a == "--" or a == "--ros-args":
            i += 1
            continue
        if a == "--params-file" and i + 1 < len(args):
            value = read_params_file(args[i + 1], node_name).get(name, value)
            i += 2
            continue
        if a in ("-p", "--param") and i + 1 < len(args):
            key, sep, text = args[i + 1].partition(":=")
            if sep and key.rpartition(":")[2] == name and \
                    key.rpartition(":")[0] in ("", node_name):
                value = yaml.safe_load(text) if text else value
            i += 2
            continue
        i += 1
    return value
