"""colcon builds the workspace into an ament install tree with the console script in lib/<pkg>."""

import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
COLCON = os.path.join(os.path.dirname(sys.executable), "colcon")


@pytest.mark.skipif(not os.path.exists(COLCON), reason="colcon not in this venv")
def test_colcon_build_installs_ament_layout(tmp_path):
    env = dict(os.environ, AMENT_PREFIX_PATH=os.path.dirname(os.path.dirname(sys.executable)))
    cmd = [COLCON, "--log-base", str(tmp_path / "log"), "build", "--base-paths",
           os.path.join(ROOT, "ros2_ws", "src"), "--build-base", str(tmp_path / "build"),
           "--install-base", str(tmp_path / "install")]
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    inst = tmp_path / "install"
    for pkg in ("ftc_core", "ftc_ros", "ftc_sim", "ftc_controller", "ftc_supervisor",
                "ftc_compose"):
        assert (inst / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).exists()
        assert (inst / pkg / "share" / pkg / "package.xml").exists()
    exe = inst / "ftc_core" / "lib" / "ftc_core" / "ftc_scenario"
    assert exe.exists()
    assert (inst / "ftc_core" / "share" / "ftc_core" / "data" / "puma600.urdf").exists()
    # the params file the README's native commands name
    assert (inst / "ftc_core" / "share" / "ftc_core" / "config" / "paper_puma600.yaml").exists()
    # the installed script runs (with the venv's interpreter, thanks to colcon in the venv)
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 0 and "--params-file" in out.stdout
    for pkg, exe_name in (("ftc_sim", "ftc_sim_node"), ("ftc_controller", "ftc_controller_node"),
                          ("ftc_supervisor", "ftc_supervisor_node"),
                          ("ftc_compose", "ftc_compose")):
        assert (inst / pkg / "lib" / pkg / exe_name).exists()
    # run one installed node: a bad parameter is a clear error, exit 2, no traceback
    node = inst / "ftc_sim" / "lib" / "ftc_sim" / "ftc_sim_node"
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    bad = subprocess.run([str(node), "--ros-args", "-p", "phase2.cycle:=-1.0"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2, bad.stderr
    assert "phase2.cycle" in bad.stderr and "Traceback" not in bad.stderr
    # the composition entry point finds the three node packages from the install tree
    comp = inst / "ftc_compose" / "lib" / "ftc_compose" / "ftc_compose"
    bad = subprocess.run([str(comp), "sim", "planner", "--ros-args"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown node 'planner'" in bad.stderr, bad.stderr
    bad = subprocess.run([str(comp), "--ros-args", "-p", "phase2.cycle:=-1.0"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2, bad.stderr
    assert "phase2.cycle" in bad.stderr and "Traceback" not in bad.stderr
    shutil.rmtree(tmp_path / "build", ignore_errors=True)
