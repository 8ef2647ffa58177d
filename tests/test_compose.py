"""ftc_compose: the nodes composed into one process (own domain id, loopback only)."""

from __future__ import annotations

import subprocess

import pytest

from ftc_compose.compose import clock_args, parse_roles, realtime_conflict, split_argv
from ftc_core.params import load
from ftc_core.scenario import run_offline

from ros_graph import CONFIG, Graph, assert_states_equal

T_RUN = 6.0      # nominal, the failure at 2.5 s, its detection and re-plan, phase 1 under way
T_FULL = 35.0    # the paper scenario to t_f


def test_roles_default_to_all_three_in_the_sims_order():
    assert parse_roles([]) == ["sim", "supervisor", "controller"]
    assert parse_roles(["controller", "sim"]) == ["sim", "controller"]


@pytest.mark.parametrize("args, says", [(["sim", "planner"], "unknown node 'planner'"),
                                        (["sim", "sim"], "sim named twice")])
def test_a_bad_role_is_named(args, says):
    with pytest.raises(ValueError, match=says):
        parse_roles(args)


def test_each_role_names_its_nodes_class_and_name():
    import importlib
    from ftc_compose.compose import ROLES
    from ftc_ros import qos
    from ftc_ros.node_kit import FtcNode
    for name, module, cls in ROLES.values():
        assert issubclass(getattr(importlib.import_module(module), cls), FtcNode)
        assert name in qos.INTERFACES
    assert {r[0] for r in ROLES.values()} == set(qos.INTERFACES)


def test_own_arguments_stop_at_ros_args():
    argv = ["ftc_compose", "sim", "--ros-args", "-p", "a:=1", "--ros-args", "-p", "b:=2"]
    assert split_argv(argv) == (["sim"], argv[2:])
    assert split_argv(["ftc_compose"]) == ([], [])


def test_the_sim_runs_on_the_wall_clock_the_others_on_clock():
    assert clock_args(["sim", "controller"]) == [
        "--ros-args", "-p", "use_sim_time:=false", "-p", "ftc_sim:use_sim_time:=false",
        "-p", "ftc_controller:use_sim_time:=true"]


@pytest.mark.parametrize("user, want", [
    ([], {"ftc_sim": False, "ftc_controller": True, "ftc_supervisor": True}),
    # a wildcard of the user's (the params file's, or -p) does not turn the sim's on
    (["--params-file", CONFIG, "-p", "use_sim_time:=true"],
     {"ftc_sim": False, "ftc_controller": True, "ftc_supervisor": True}),
    # one of the user's for a node replaces ours
    (["-p", "use_sim_time:=true", "-p", "ftc_controller:use_sim_time:=false"],
     {"ftc_sim": False, "ftc_controller": False, "ftc_supervisor": True})])
def test_each_node_gets_its_clock_and_the_users_own_rule_wins(user, want):
    """rcl's precedence, which clock_args relies on (checked on the nodes' names)."""
    import rclpy
    from ros_graph import fresh_domain_id
    ctx = rclpy.Context()
    args = ["x", *clock_args(["sim", "supervisor", "controller"]), "--ros-args", *user]
    rclpy.init(args=args, context=ctx, domain_id=fresh_domain_id())
    try:
        got = {}
        for name in ("ftc_sim", "ftc_controller", "ftc_supervisor"):
            n = rclpy.create_node(name, context=ctx, start_parameter_services=False)
            got[name] = n.get_parameter("use_sim_time").value
            n.destroy_node()
        assert got == want
    finally:
        rclpy.shutdown(context=ctx)


def test_realtime_keeps_the_controller_out_of_the_sims_process():
    assert "re-plan" in realtime_conflict(["sim", "supervisor", "controller"], "realtime")
    assert realtime_conflict(["sim", "supervisor"], "realtime") is None
    assert realtime_conflict(["supervisor", "controller"], "realtime") is None
    assert realtime_conflict(["sim", "controller"], "lockstep") is None


def _compose(*roles):
    from ftc_ros.procs import executable
    return (executable("ftc_compose"), "ftc_sim" if not roles or "sim" in roles else roles[0],
            *roles)


def _lockstep(tmp_path, which, t_f=T_RUN):
    g = Graph(tmp_path, {"scenario.t_final": t_f, "sim.expected_subscribers": 3}, which=which)
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= t_f - 1e-9, 300), \
            f"run stalled at {g.mon.last_time()} s\n{g.logs()}"
        assert g.mon.spin_until(lambda: "replan" in g.mon.diag.get("ftc_supervisor", {}), 10), \
            g.mon.diag
    except BaseException:
        g.close()
        raise
    return g, g.close()


def test_all_three_in_one_process_are_the_offline_run(tmp_path):
    """The whole paper run: nominal, failure, re-plan, phase 1, phase 2, the landing."""
    g, codes = _lockstep(tmp_path, (_compose(),), T_FULL)
    assert codes == {"ftc_sim": 0}
    assert [(d.joint, d.mode, round(d.time, 9)) for d in g.mon.faults] == \
        [(4, "free_swinging", 2.51)]
    assert g.mon.diag["ftc_supervisor"]["replan"].startswith("success")
    assert {"ftc_sim", "ftc_supervisor", "ftc_controller"} <= set(g.mon.diag)
    assert "Traceback" not in g.logs()
    assert g.mon.diag["ftc_controller"]["phase"] == "landed"
    off = run_offline(load(CONFIG).updated({"scenario.t_final": T_FULL}))
    assert_states_equal(g.mon, off.traj, 1e-9)


def test_the_sim_and_the_supervisor_composed_beside_a_controller_process(tmp_path):
    g, codes = _lockstep(tmp_path, (_compose("sim", "supervisor"),
                                    ("ftc_controller_node", "ftc_controller")))
    assert codes == {"ftc_sim": 0, "ftc_controller": 0}
    assert len(g.mon.faults) == 1 and g.mon.faults[0].joint == 4
    assert "Traceback" not in g.logs()
    off = run_offline(load(CONFIG).updated({"scenario.t_final": T_RUN}))
    assert_states_equal(g.mon, off.traj, 1e-9)


@pytest.mark.parametrize("how", ["-p", "params file", "the sim's own rule"])
def test_a_realtime_sim_with_the_controller_composed_is_refused_before_anything_opens(
        tmp_path, how):
    """Refused before the sim is built: the bag its sim.record names (an earlier run's
    here) is left as it was."""
    from ftc_ros.procs import executable, ros_args, ros_env
    from ros_graph import fresh_domain_id
    bag = tmp_path / "earlier.mcap"
    bag.write_bytes(b"an earlier run")
    args = ros_args(CONFIG, {"sim.record": str(bag)})
    if how == "-p":
        args += ["-p", "sim.mode:=realtime"]
    elif how == "params file":
        f = tmp_path / "rt.yaml"
        f.write_text("/**:\n  ros__parameters:\n    sim.mode: realtime\n")
        args += ["--params-file", str(f)]
    else:
        args += ["-p", "ftc_sim:sim.mode:=realtime"]
    res = subprocess.run([executable("ftc_compose"), *args], env=ros_env(fresh_domain_id()),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert "re-plan" in res.stderr and "Traceback" not in res.stderr + res.stdout
    assert bag.read_bytes() == b"an earlier run"


def test_an_unknown_role_exits_2_before_ros_starts():
    from ftc_ros.procs import executable, ros_env
    from ros_graph import fresh_domain_id
    res = subprocess.run([executable("ftc_compose"), "planner", "--ros-args"],
                         env=ros_env(fresh_domain_id()), capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and "unknown node 'planner'" in res.stderr


@pytest.mark.realtime
def test_a_realtime_sim_and_supervisor_composed_isolate_the_failure(tmp_path):
    """The composition realtime allows: the supervisor's callbacks take turns with the sim's
    ticks, the controller in its own process."""
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 3.0, "fault.time": 1.0},
              which=(_compose("sim", "supervisor"), ("ftc_controller_node", "ftc_controller")))
    try:
        assert g.mon.spin_until(lambda: bool(g.mon.faults), 30.0), g.logs()
        g.mon.spin_until(lambda: g.mon.last_time() >= 2.0, 10.0)
    finally:
        codes = g.close()
    assert codes == {"ftc_sim": 0, "ftc_controller": 0} and "Traceback" not in g.logs()
    d = g.mon.faults[0]
    assert (d.joint, d.mode) == (4, "free_swinging"), g.mon.faults
    assert 1.0 < d.time <= 1.5, d.time
