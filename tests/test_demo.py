"""ftc_demo end to end on a short run: the nodes as processes, the report, the exit codes."""

from __future__ import annotations

import json
import subprocess

import pytest

from ros_graph import CONFIG, fresh_domain_id


@pytest.mark.parametrize("compose", [False, True], ids=["three processes", "composed"])
def test_the_demo_runs_detects_and_reports(tmp_path, compose):
    from ftc_ros.procs import executable, ros_env
    out = tmp_path / "demo"
    cmd = [executable("ftc_demo"), "--params-file", CONFIG, "--out", str(out),
           "--set", "scenario.t_final=3.0", "--domain-id", str(fresh_domain_id()),
           "--timeout", "120", *(["--compose"] if compose else [])]
    res = subprocess.run(cmd, env=ros_env(), capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    r = json.loads((out / "result.json").read_text())
    want = {"ftc_sim"} if compose else {"ftc_sim", "ftc_supervisor", "ftc_controller"}
    assert set(r["exit_codes"]) == want and set(r["exit_codes"].values()) == {0}
    assert r["fault"]["detected_joint"] == "joint_5", r["fault"]
    assert r["fault"]["detection_delay"] == pytest.approx(0.01, abs=1e-9), r["fault"]
    logs = "".join(f.read_text() for f in out.glob("*.log"))
    assert "Traceback" not in logs
