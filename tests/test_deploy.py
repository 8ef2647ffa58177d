"""Deployment files, checked without a Docker engine: they parse, what they copy exists, and
the commands they run are entry points the packages really install."""

import os
import re

import yaml

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def _entry_points():
    eps = {}
    for pkg in os.listdir(os.path.join(ROOT, "src")):
        setup = os.path.join(ROOT, "src", pkg, "setup.py")
        if os.path.exists(setup):
            for exe, target in re.findall(r'"(\w+) = ([\w.]+:\w+)"', open(setup).read()):
                eps[exe] = pkg
    return eps


def test_dockerfile_copies_existing_paths_and_runs_a_node():
    text = open(os.path.join(ROOT, "docker", "Dockerfile")).read()
    assert text.startswith("#") and "FROM ros:jazzy-ros-base" in text
    for src in re.findall(r"^COPY (\S+) ", text, flags=re.M):
        assert os.path.exists(os.path.join(ROOT, src)), src
    assert "colcon build" in text
    cmd = re.search(r'^CMD (\[.*\])', text, flags=re.M).group(1)
    parts = yaml.safe_load(cmd)
    assert parts[:2] == ["ros2", "run"] and _entry_points()[parts[3]] == parts[2]


def test_compose_runs_each_node_in_its_own_container():
    doc = yaml.safe_load(open(os.path.join(ROOT, "docker", "compose.yaml")))
    eps = _entry_points()
    seen = set()
    for name, svc in doc["services"].items():
        cmd = svc["command"]
        assert cmd[:2] == ["ros2", "run"] and eps[cmd[3]] == cmd[2], name
        cfg = cmd[cmd.index("--params-file") + 1]
        assert cfg.startswith("/ftc/") and os.path.exists(os.path.join(ROOT, cfg[len("/ftc/"):]))
        seen.add(cmd[3])
    assert seen == {"ftc_sim_node", "ftc_supervisor_node", "ftc_controller_node"}
    assert doc["x-ftc"]["build"]["dockerfile"] == "docker/Dockerfile"


def test_readme_documents_the_commands_the_containers_run():
    readme = open(os.path.join(ROOT, "README.md")).read()
    for exe in ("ros2 run ftc_sim ftc_sim_node", "ros2 run ftc_supervisor ftc_supervisor_node",
                "ros2 run ftc_controller ftc_controller_node"):
        assert exe in readme
