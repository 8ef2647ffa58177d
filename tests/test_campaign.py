"""ftc_campaign: the spec, reproducible draws, resume, and the same results locally, on a
LocalCluster and on a Dask cluster that loses a worker mid-campaign."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from ftc_core.campaign.outcome import RUN_FIELDS, run_scenario
from ftc_core.campaign.spec import SpecError, load_spec
from ftc_core.campaign.store import ResultStore
from ftc_core.campaign.summary import wilson

ROOT = Path(__file__).resolve().parents[1]
BASE = str(ROOT / "config" / "paper_puma600.yaml")
BIN = Path(sys.executable).parent
Q_D = [0.0987, 1.2770, 0.2938, 1.5707963, 0.9103, 0.61]


def _spec(tmp_path: Path, doc: dict, name: str = "spec.yaml") -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return str(path)


# short scenarios (a failure at ~1 s, 6 s run): ~0.4 s each, long enough to kill mid-run
SMALL = {"base": BASE, "seed": 5,
         "params": {"scenario.t_final": 6.0, "fault.time": {"uniform": [0.8, 1.5], "round": 2}},
         "variations": [
             {"name": "payload", "count": 4,
              "params": {"robot.tool_mass": {"uniform": [0.1, 1.0], "round": 2}}},
             {"name": "model", "count": 3,
              "params": {"model.mass_scale": [1, 1, {"uniform": [0.9, 1.1]}, 1, 1, 1]}},
             {"name": "joint", "count": 3, "params": {"fault.joint": {"choice": [2, 4, 6]}}}]}


def _comparable(path: Path) -> dict:
    """results.jsonl by scenario, without the fields that say where and when it ran."""
    out = {}
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        key = (rec["variation"], rec["index"])
        assert key not in out, f"{key} written twice"
        out[key] = {k: v for k, v in rec.items() if k not in RUN_FIELDS}
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The SMALL campaign run in this process, one scenario after another."""
    tmp = tmp_path_factory.mktemp("ref")
    spec = load_spec(_spec(tmp, SMALL))
    store = ResultStore(str(tmp / "out"))
    for sc in spec.scenarios():
        store.append(run_scenario(sc))
    return _comparable(Path(store.path))


def test_a_spec_with_bad_entries_is_refused_naming_each(tmp_path):
    doc = {"base": BASE, "seed": 1, "colour": "red",
           "params": {"fault.tim": 2.0},
           "variations": [
               {"name": "a", "count": 0, "params": {"phase2.epsilon": 0.1}},
               {"name": "a", "count": 2, "params": {
                   "robot.tool_mass": {"uniform": [1.0, 0.1]},
                   "fault.time": {"normal": [2.0, -1.0]},
                   "fault.joint": {"choice": []},
                   "sim.dt": {"gaussian": [0.001, 0.0]},
                   "robot.viscous": [0, 0, {"uniform": [0, "x"]}],
                   "robot.tool_offset": {"target_on_manifold": {"q_center": Q_D}}}}]}
    with pytest.raises(SpecError) as e:
        load_spec(_spec(tmp_path, doc))
    text = str(e.value)
    for needle in ("colour: unknown key", "fault.tim: unknown parameter",
                   "count must be an integer >= 1", "phase2.epsilon: removed",
                   "name used twice", "robot.tool_mass: uniform: [a, b] needs a <= b",
                   "fault.time: normal: [mu, sigma] needs sigma >= 0",
                   "fault.joint: choice needs a non-empty list", "sim.dt: a draw is one of",
                   "robot.viscous: must have 6 elements", "robot.viscous[2]: uniform must hold",
                   "robot.tool_offset: target_on_manifold draws scenario.p_desired only"):
        assert needle in text, f"{needle!r} not in\n{text}"
    assert len(e.value.problems) == 12


def test_draws_the_parameter_table_refuses_are_found_before_anything_runs(tmp_path):
    doc = {"base": BASE, "seed": 1, "variations": [
        {"name": "negative mass", "count": 50,
         "params": {"robot.tool_mass": {"normal": [0.0, 1.0]}}}]}
    spec = load_spec(_spec(tmp_path, doc))
    with pytest.raises(SpecError) as e:
        spec.scenarios()
    assert "variation 'negative mass' index" in str(e.value)
    assert "parameter robot.tool_mass: must be >= 0" in str(e.value)
    # the command refuses it with exit 2 and writes nothing
    out = tmp_path / "out"
    r = subprocess.run([str(BIN / "ftc_campaign"), "--spec", str(tmp_path / "spec.yaml"),
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "robot.tool_mass" in r.stderr
    assert not (out / "results.jsonl").exists()


def test_draws_depend_on_seed_variation_and_index_only(tmp_path):
    a = load_spec(_spec(tmp_path, SMALL, "a.yaml")).scenarios()
    # the same variations in another order, one with more scenarios, one parameter added
    other = dict(SMALL, variations=[
        dict(SMALL["variations"][2]),
        dict(SMALL["variations"][0], count=6),
        dict(SMALL["variations"][1], params=dict(SMALL["variations"][1]["params"],
                                                 **{"robot.tool_com": [0.0, 0.0, 0.05]}))])
    b = {s.key: s.overrides for s in load_spec(_spec(tmp_path, other, "b.yaml")).scenarios()}
    for s in a:
        drawn = {k: v for k, v in b[s.key].items() if k != "robot.tool_com"}
        assert drawn == s.overrides, s.key
    c = load_spec(_spec(tmp_path, SMALL, "a.yaml"), seed_override=6).scenarios()
    assert [s.overrides for s in c] != [s.overrides for s in a]
    masses = [s.overrides["model.mass_scale"] for s in a if s.variation == "model"]
    assert all(m[:2] == [1, 1] and m[3:] == [1, 1, 1] and 0.9 <= m[2] <= 1.1 for m in masses)
    assert len({m[2] for m in masses}) == 3


def test_targets_are_drawn_on_the_failed_joints_own_manifold(tmp_path):
    """A joint-4 failure gets targets reachable with joint 4's axis vertical (drawn on joint
    5's manifold, as the old campaign did, no joint-4 failure could ever be recovered)."""
    from ftc_core.build import plant_robot
    from ftc_core.campaign.spec import _rng, configuration_on_manifold
    from ftc_core.params import load
    from ftc_core.replan import h_constraint, plan_final_configuration
    arg = {"q_center": Q_D, "q_spread": [0.3, 0.1, 0.1, 0.3, 0.3, 0.3]}
    doc = {"base": BASE, "seed": 2, "variations": [
        {"name": f"joint {j}", "count": 4, "params": {
            "fault.joint": j, "scenario.p_desired": {"target_on_manifold": arg}}}
        for j in (4, 5, 6)]}
    for sc in load_spec(_spec(tmp_path, doc)).scenarios():
        p = load(BASE).updated(sc.overrides)
        robot = plant_robot(p)
        j = p["fault.joint"] - 1
        q = configuration_on_manifold(p, arg, _rng(2, sc.variation, sc.index,
                                                   "scenario.p_desired"))
        assert robot.within_limits(q), sc.key
        assert np.linalg.norm(h_constraint(robot, q, j)) < 1e-12, sc.key
        assert np.allclose(robot.fk(q), p["scenario.p_desired"], atol=1e-6), sc.key
        if j == 4:   # the paper's joint: near the paper's q^d, the re-plan finds it
            plan = plan_final_configuration(robot, np.array(p["scenario.p_desired"]), j,
                                            np.array(p["scenario.q0"]))
            assert plan.residual < 1e-9, sc.key


def test_wilson_interval():
    assert wilson(20, 20)[1] == 1.0 and 0.83 < wilson(20, 20)[0] < 0.84
    lo, hi = wilson(10, 20)
    assert abs(lo - 0.299) < 1e-3 and abs(hi - 0.701) < 1e-3


def _campaign(spec: str, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "ftc_campaign"), "--spec", spec, "--out", str(out),
                             "--quiet", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_lines(path: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        # whole lines only: the one being written may be cut by the test's kill
        lines = path.read_text().count("\n") if path.exists() else 0
        if lines >= n:
            return lines
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"{path}: fewer than {n} lines after {timeout} s")


def test_a_killed_campaign_resumes_without_redoing_finished_scenarios(tmp_path, reference):
    spec = _spec(tmp_path, SMALL)
    out = tmp_path / "out"
    proc = _campaign(spec, out, "--workers", "1")
    _wait_lines(out / "results.jsonl", 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    # the records written whole (the kill may have cut the one being written)
    first = [ln[:-1] for ln in (out / "results.jsonl").read_text().splitlines(keepends=True)
             if ln.endswith("\n")]
    assert 3 <= len(first) < 10
    with open(out / "results.jsonl", "a") as fh:   # as if the kill came mid-write
        fh.write('{"variation": "joint", "ind')
    r = subprocess.run([str(BIN / "ftc_campaign"), "--spec", spec, "--out", str(out),
                        "--workers", "2", "--quiet", "--no-figures"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{len(first)} already in" in r.stderr and f"{10 - len(first)} to run" in r.stderr
    lines = (out / "results.jsonl").read_text().splitlines()
    assert lines[:len(first)] == first       # finished records kept as written, not redone
    assert _comparable(out / "results.jsonl") == reference
    assert "| payload | 4 |" in (out / "summary.md").read_text()


def test_each_record_counts_the_commands_the_controller_clamped(reference):
    # none of these draws asks more than the PUMA's actuators give
    assert [r["saturated_samples"] for r in reference.values()] == [0] * len(reference)


def test_a_dir_of_another_spec_is_refused(tmp_path):
    doc = dict(SMALL, variations=[dict(SMALL["variations"][0], count=1)])
    spec = _spec(tmp_path, doc)
    out = tmp_path / "out"
    r = subprocess.run([str(BIN / "ftc_campaign"), "--spec", spec, "--out", str(out),
                        "--quiet", "--no-figures", "--workers", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(BIN / "ftc_campaign"), "--spec", spec, "--out", str(out),
                        "--seed", "99", "--quiet"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "drew other values for 'payload' index 0" in r.stderr


def test_a_local_cluster_gives_the_local_results(tmp_path, reference):
    from distributed import LocalCluster
    spec = _spec(tmp_path, SMALL)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        r = subprocess.run([str(BIN / "ftc_campaign"), "--spec", spec, "--out",
                            str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address,
                            "--quiet", "--no-figures"], capture_output=True, text=True,
                           timeout=300)
    assert r.returncode == 0, r.stderr
    assert _comparable(tmp_path / "dask" / "results.jsonl") == reference
    # and on local processes
    r = subprocess.run([str(BIN / "ftc_campaign"), "--spec", spec, "--out",
                        str(tmp_path / "local"), "--workers", "2", "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert _comparable(tmp_path / "local" / "results.jsonl") == reference
    for png in ("rates.png", "errors.png", "vs_robot_tool_mass.png", "vs_fault_time.png"):
        assert (tmp_path / "local" / png).stat().st_size > 1000, png


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_worker_killed_mid_campaign_loses_nothing(tmp_path, reference):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=open(logs / "s.log", "w"))]
    try:
        for i in range(2):
            # no nanny: the worker is this process, so the kill is a lost worker, not a restart
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", addr, "--no-nanny", "--nthreads", "1",
                 "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{i}"],
                stdout=subprocess.DEVNULL, stderr=open(logs / f"w{i}.log", "w")))
        spec = _spec(tmp_path, SMALL)
        out = tmp_path / "out"
        camp = _campaign(spec, out, "--scheduler", addr, "--no-figures")
        victim = procs[1]
        # kill once the victim has finished a scenario, so it holds the next one
        end = time.monotonic() + 180
        while time.monotonic() < end:
            recs = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()] \
                if (out / "results.jsonl").exists() else []
            if any(r["worker"].endswith(f":{victim.pid}") for r in recs):
                break
            assert camp.poll() is None, camp.communicate()
            time.sleep(0.02)
        else:
            raise AssertionError("the victim worker never finished a scenario")
        assert len(recs) < 10
        victim.send_signal(signal.SIGKILL)
        stdout, stderr = camp.communicate(timeout=300)
        assert camp.returncode == 0, stderr
        after = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
        survivor = procs[2].pid
        assert any(r["worker"].endswith(f":{survivor}") for r in after[len(recs):])
        assert not any(r["outcome"] == "crashed" for r in after)
        assert _comparable(out / "results.jsonl") == reference
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGKILL)
            p.wait(timeout=30)


@pytest.mark.parametrize("name", ["robustness", "ur5", "ur10", "panda", "periods"])
def test_every_shipped_campaign_spec_draws_its_scenarios(name):
    """The specs in config/campaigns load, every draw passes the parameter table, and the
    failure times are drawn off the control grid."""
    import pathlib

    from ftc_core.campaign.spec import load_spec
    root = pathlib.Path(__file__).resolve().parents[1]
    spec = load_spec(str(root / "config" / "campaigns" / f"{name}.yaml"))
    scenarios = spec.scenarios()
    assert len(scenarios) == sum(v.count for v in spec.variations) >= 40
    times = [s.overrides["fault.time"] for s in scenarios]
    assert all(abs(t * 100 - round(t * 100)) > 1e-6 for t in times)
