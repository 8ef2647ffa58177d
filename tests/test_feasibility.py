"""Which failures the method can recover, and why not (ftc_feasibility)."""

import os
import re
import subprocess
import sys

import pytest

from ftc_core.feasibility import assess
from ftc_core.params import load

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")


@pytest.fixture(scope="module")
def paper_rows():
    return {r.joint: r for r in assess(load(CONFIG))}


def test_paper_arm_joint_by_joint(paper_rows):
    r = paper_rows
    assert r["joint_5"].recoverable and r["joint_5"].driving_joint == "joint_1"
    assert r["joint_5"].a2bar_over_a3bar == pytest.approx(2.591, abs=1e-3)
    for j in ("joint_2", "joint_3"):
        assert not r[j].recoverable and not r[j].axis_can_be_vertical
        assert "never vertical" in r[j].reason
    assert not r["joint_6"].recoverable and "no coupling authority" in r["joint_6"].reason
    assert not r["joint_1"].recoverable and "between the base and the free joint" in r["joint_1"].reason
    assert not r["joint_4"].recoverable and "out of reach by" in r["joint_4"].reason


def test_off_axis_payload_gives_joint6_authority():
    p = load(CONFIG, ["robot.tool_mass=0.5", "robot.tool_com=[0.05, 0.0, 0.1]"])
    r6 = {r.joint: r for r in assess(p)}["joint_6"]
    assert r6.recoverable and r6.a2bar_over_a3bar > 1.0


def test_cli_table():
    res = subprocess.run([sys.executable, "-m", "ftc_core.feasibility", "--params-file", CONFIG],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and re.search(r"^joint_5 +True ", res.stdout, re.M)
