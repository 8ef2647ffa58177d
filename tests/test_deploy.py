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


def test_dockerfile_pins_the_lock_versions():
    text = open(os.path.join(ROOT, "docker", "Dockerfile")).read()
    lock = dict(line.strip().split("==") for line in open(os.path.join(ROOT, "requirements.lock"))
                if "==" in line)
    pins = re.findall(r"([\w.-]+)==([\w.]+)", text)
    assert {"pin", "mcap", "dask", "distributed", "tqdm"} <= {name for name, _ in pins}
    for name, version in pins:
        assert lock.get(name) == version, f"{name}=={version} in the Dockerfile, lock says {lock.get(name)}"


def test_campaign_compose_runs_a_scheduler_workers_and_the_campaign():
    doc = yaml.safe_load(open(os.path.join(ROOT, "docker", "campaign.compose.yaml")))
    svc = doc["services"]
    assert svc["scheduler"]["command"][:2] == ["dask", "scheduler"]
    port = svc["scheduler"]["command"][svc["scheduler"]["command"].index("--port") + 1]
    assert svc["worker"]["command"][:3] == ["dask", "worker", f"tcp://scheduler:{port}"]
    cmd = svc["campaign"]["command"]
    assert cmd[:2] == ["ros2", "run"] and _entry_points()[cmd[3]] == cmd[2] == "ftc_core"
    assert cmd[cmd.index("--scheduler") + 1] == f"tcp://scheduler:{port}"
    spec = cmd[cmd.index("--spec") + 1]
    assert spec.startswith("/ftc/") and os.path.exists(os.path.join(ROOT, spec[len("/ftc/"):]))
    readme = open(os.path.join(ROOT, "README.md")).read()
    assert "docker/campaign.compose.yaml" in readme
