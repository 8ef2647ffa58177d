"""Any serial arm from its URDF: the UR5, UR10 and Panda of example-robot-data, and the PUMA.

FK of the Pinocchio model against an independent product of the URDF's own joint
transforms; joints that can never be vertical refused with the reason on every arm; the UR5
scenario converging offline and over DDS in lockstep (equal to 1e-9); descriptions ftc cannot
use refused with what was found.
"""

from __future__ import annotations

import functools
import json
import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ftc_core import build
from ftc_core.recovery import plan_recovery
from ftc_core.description import DescriptionError, load_arm, resolve
from ftc_core.feasibility import assess
from ftc_core.params import ParameterError, Params, load
from ftc_core.replan import NotRecoverable
from ftc_core.robot import Robot, RobotConfig
from ftc_core.scenario import run_offline

ROOT = os.path.join(os.path.dirname(__file__), "..")
CFG = {a: os.path.join(ROOT, "config", f) for a, f in
       (("puma600", "paper_puma600.yaml"), ("ur5", "ur5.yaml"), ("ur10", "ur10.yaml"),
        ("panda", "panda.yaml"))}
ARMS = ("puma600", "ur5", "ur10", "panda")


# ------------------------------------------------------------------ independent URDF FK
def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _axis_angle(axis, th):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def _origin(el):
    T = np.eye(4)
    o = el.find("origin")
    if o is not None:
        T[:3, :3] = _rpy(*[float(x) for x in o.get("rpy", "0 0 0").split()])
        T[:3, 3] = [float(x) for x in o.get("xyz", "0 0 0").split()]
    return T


def urdf_fk(path: str, frame: str, q_by_joint: dict[str, float]) -> np.ndarray:
    """World pose of a link by walking the URDF's joints from the link up to the root, each
    joint origin times its rotation about its axis -- no Pinocchio."""
    joints = {j.find("child").get("link"): j for j in ET.parse(path).getroot().findall("joint")}
    T = np.eye(4)
    link = frame
    while link in joints:
        j = joints[link]
        A = _origin(j)
        if j.get("type") in ("revolute", "continuous"):
            R = np.eye(4)
            axis = [float(x) for x in j.find("axis").get("xyz").split()]
            R[:3, :3] = _axis_angle(axis, q_by_joint.get(j.get("name"), 0.0))
            A = A @ R
        T = A @ T
        link = j.find("parent").get("link")
    return T


@pytest.mark.parametrize("arm", ARMS)
def test_fk_of_the_model_equals_the_urdf_joint_product(arm):
    r = Robot(RobotConfig(urdf=arm, tool_offset=0.15))
    rng = np.random.default_rng(11)
    for _ in range(12):
        q = rng.uniform(np.maximum(r.lower, -math.pi), np.minimum(r.upper, math.pi))
        T = urdf_fk(r.arm.urdf_path, r.arm.tool_frame, dict(zip(r.joint_names, q)))
        expected = T[:3, 3] + 0.15 * T[:3, 2]                  # task point on the tool's z
        assert np.max(np.abs(r.fk(q) - expected)) <= 1e-12
        # each joint's world axis: the URDF axis turned by its joint frame
        axes = r.joint_axes(q)
        for j, name in enumerate(r.joint_names):
            child = next(el.find("child").get("link") for el in
                         ET.parse(r.arm.urdf_path).getroot().findall("joint")
                         if el.get("name") == name)
            Tj = urdf_fk(r.arm.urdf_path, child, dict(zip(r.joint_names, q)))
            el = next(el for el in ET.parse(r.arm.urdf_path).getroot().findall("joint")
                      if el.get("name") == name)
            a = np.array([float(x) for x in el.find("axis").get("xyz").split()])
            assert np.max(np.abs(axes[j] - Tj[:3, :3] @ (a / np.linalg.norm(a)))) <= 1e-12


def test_each_arm_has_the_urdf_joints_limits_and_efforts():
    ur5 = Robot(RobotConfig(urdf="ur5"))
    assert ur5.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                               "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    assert ur5.effort_limit.tolist() == [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
    assert ur5.upper[2] == pytest.approx(math.pi) and ur5.lower[0] == pytest.approx(-2 * math.pi)
    panda = Robot(RobotConfig(urdf="panda"))
    assert panda.nv == 7 and panda.arm.locked == ("panda_finger_joint1", "panda_finger_joint2")
    assert panda.effort_limit.tolist() == [87.0] * 4 + [12.0] * 3
    puma = Robot()
    assert puma.joint_names == tuple(f"joint_{i}" for i in range(1, 7)) and puma.name == "puma600"


@functools.lru_cache(maxsize=None)
def assessed(arm: str) -> tuple:
    """ftc_feasibility's rows for a shipped config, computed once for this file's tests."""
    return tuple(assess(load(CFG[arm])))


@pytest.mark.parametrize("arm,never", [("puma600", (2, 3)), ("ur5", (2, 3, 4)),
                                       ("ur10", (2, 3, 4)), ("panda", (2,))])
def test_a_joint_whose_axis_is_never_vertical_is_refused_with_its_reason(arm, never):
    p = load(CFG[arm])
    rows = {r.joint: r for r in assessed(arm)}
    robot = build.model_robot(p)
    for j in range(robot.nv):
        row = rows[robot.joint_names[j]]
        if j + 1 in never:
            assert row.recoverable is False and row.axis_can_be_vertical is False
            assert "its axis is never vertical" in row.reason
            assert robot.joint_names[j] in row.reason
            with pytest.raises(NotRecoverable, match="never vertical"):
                plan_recovery(robot, np.array(p["scenario.p_desired"]), j,
                              np.array(p["scenario.q_nominal_goal"]))
        else:
            assert row.axis_can_be_vertical is True
    # the base joint has no driver below it, on every arm
    assert "needs an actuated joint between the base" in rows[robot.joint_names[0]].reason


def test_feasibility_of_the_shipped_scenarios():
    """Which joint each config can recover, and why the others cannot (README table)."""
    found = {arm: {r.joint: r for r in assessed(arm)} for arm in ARMS}
    ok = {arm: [j for j, r in found[arm].items() if r.recoverable] for arm in ARMS}
    assert ok["puma600"] == ["joint_5"]
    assert ok["ur5"] == ["wrist_2_joint"] and ok["ur10"] == ["wrist_2_joint"]
    assert "panda_joint6" in ok["panda"]
    # tool on its own axis
    assert "no coupling authority" in found["ur5"]["wrist_3_joint"].reason
    # vertical only over joint 1's axis
    assert "same line" in found["panda"]["panda_joint3"].reason


@pytest.fixture(scope="module")
def ur5_offline():
    return run_offline(load(CFG["ur5"]))


def test_ur5_wrist_failure_during_motion_converges_offline(ur5_offline):
    res = ur5_offline.result
    assert res["robot"] == "ur5" and res["fault"]["joint"] == "wrist_2_joint"
    assert res["fault"]["detected_joint"] == "wrist_2_joint"
    assert res["fault"]["detection_delay"] <= 0.030 + 1e-9
    assert res["phase2"]["driving_joint"] == "shoulder_pan_joint"
    assert res["recovered"] is True
    e = res["errors"]
    assert e["qB"] <= 2e-3 and e["qB_dot"] <= 5e-5 and e["p_mm"] <= 0.5 and e["qA"] <= 1e-4
    # the failure came during the motion, not at rest, and the link swung after it
    assert res["fault"]["injected_at"] < 5.0 and res["phase2"]["qdot_B_at_start"] > 0.1
    assert np.all(np.array(res["tau_peak"]) <= Robot(RobotConfig(urdf="ur5")).effort_limit)


@pytest.mark.parametrize("arm", ("ur10", "panda"))
def test_ur10_and_panda_scenarios_converge_offline(arm):
    res = run_offline(load(CFG[arm])).result
    assert res["recovered"] is True, res["errors"]
    assert res["errors"]["qA"] <= 1e-4


def test_ur5_lockstep_over_dds_equals_offline(tmp_path, ur5_offline):
    from ros_graph import Graph, assert_states_equal

    from ftc_ros.collect import report
    g = Graph(tmp_path, {"sim.expected_subscribers": 3}, config=CFG["ur5"])
    try:
        ok = g.mon.spin_until(lambda: g.mon.last_time() >= 35.0 - 1e-9, 300.0)
        assert ok, f"run stalled at {g.mon.last_time()} s\n{g.logs()}"
        assert g.mon.spin_until(lambda: "ftc_controller" in g.mon.diag
                                and g.mon.diag["ftc_controller"].get("phase") == "landed"
                                and bool(g.mon.faults), 10.0), g.mon.diag
    finally:
        codes = g.close()
    assert all(c == 0 for c in codes.values()), (codes, g.logs())
    assert_states_equal(g.mon, ur5_offline.traj, 1e-9)
    assert g.mon.faults[0].joint == 4          # wrist_2_joint, by name on /ftc/fault
    res, _ = report(load(CFG["ur5"]), g.mon)
    assert res["recovered"] is True and res["fault"]["detected_joint"] == "wrist_2_joint"


# ------------------------------------------------------------------ refusals
def test_descriptions_ftc_cannot_use_are_refused_naming_what_was_found(tmp_path):
    with pytest.raises(ParameterError, match="robot.urdf.*neither a known arm"):
        Params.defaults().updated({"robot.urdf": "kuka_lbr"})
    with pytest.raises(ParameterError, match="robot.urdf.*package://nope/x.urdf not found"):
        Params.defaults().updated({"robot.urdf": "package://nope/x.urdf"})
    with pytest.raises(ParameterError, match="robot.tool_frame.*no frame 'flange'"):
        Params.defaults().updated({"robot.urdf": "ur5", "robot.tool_frame": "flange"})
    bad = tmp_path / "cont.urdf"
    bad.write_text(open(resolve("puma600")[0]).read().replace(
        '<joint name="joint_4" type="revolute">', '<joint name="joint_4" type="continuous">'))
    with pytest.raises(DescriptionError, match="joint_4 \\(continuous\\)"):
        load_arm(str(bad))
    with pytest.raises(ParameterError, match="robot.armature.*PUMA 600 only"):
        load(CFG["ur5"]).updated({"robot.armature": True})


def test_per_joint_vectors_follow_the_arm():
    # a 7-joint arm with the PUMA's 6-element defaults: named, and told why
    with pytest.raises(ParameterError, match="scenario.q0: has 6 elements but panda has 7 "
                                             "joints \\(the PUMA 600's default"):
        Params.defaults().updated({"robot.urdf": "panda"})
    p = load(CFG["panda"])
    assert p["robot.viscous"] == [0.0] * 7 and p["model.mass_scale"] == [1.0] * 7  # widened
    with pytest.raises(ParameterError, match="fault.joint: must be in \\[0, 7\\]"):
        p.updated({"fault.joint": 8})
    with pytest.raises(ParameterError, match="robot.coulomb: has 6 elements but panda"):
        p.updated({"robot.coulomb": [0.1] * 6})


def test_a_campaign_runs_on_another_arm(tmp_path):
    from ftc_core.campaign.cli import main
    spec = tmp_path / "ur5.yaml"
    spec.write_text(json.dumps({
        "base": CFG["ur5"], "seed": 3,
        "variations": [{"name": "tool mass", "count": 2,
                        "params": {"robot.tool_mass": {"uniform": [1.9, 2.1]}}}]}))
    out = tmp_path / "out"
    assert main(["--spec", str(spec), "--out", str(out), "--workers", "1", "--quiet",
                 "--no-figures"]) == 0
    recs = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert len(recs) == 2 and {r["outcome"] for r in recs} <= {"recovered", "failed to converge"}
    assert all(r["detections"][0]["joint"] == "wrist_2_joint" for r in recs)
