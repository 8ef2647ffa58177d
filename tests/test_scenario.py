"""End-to-end offline runs: the paper scenario, the paper law, other inputs, bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ftc_core.controller import Phase
from ftc_core.params import ParameterError, Params, load
from ftc_core.scenario import run_offline

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")


def test_paper_scenario_predictive_converges(paper_run):
    r = paper_run.result
    assert r["fault"]["detected_at"] - r["fault"]["injected_at"] <= 0.030 + 1e-9
    assert r["phase1"]["qA_error_at_T1"] <= 5e-5
    assert r["errors"]["qB"] <= 2e-3
    assert r["errors"]["qB_dot"] <= 5e-5
    assert r["errors"]["p_mm"] <= 0.5
    assert r["tau_peak"][0] <= 30.0
    assert r["phase2"]["landed_at"] is not None and r["phase2"]["driving_joint"] == "joint_1"
    assert r["recovered"] is True
    pk = r["parked"]
    assert r["recovered"] is pk["ok"] is True
    assert pk["window_s"] == pytest.approx(3.0) and pk["samples"] == 301
    assert pk["qB_max"] <= 2e-3 and pk["qA_max"] <= 1e-4 and pk["p_mm_max"] <= 0.5
    assert pk["qB_dot_rms"] <= 5e-5


def test_parked_means_every_sample_of_the_last_3_s(paper_run, paper_params):
    """A run right at the t_f sample but out of place earlier in the window (a link passing
    through q_B^d, a held joint that drifted back) is not recovered."""
    from ftc_core.results import parked
    import dataclasses
    from ftc_core import build
    robot = build.plant_robot(paper_params)
    traj, qd = paper_run.traj, paper_run.controller.summary().q_desired
    pd, B = np.array(paper_params["scenario.p_desired"]), 4
    act = np.array([0, 1, 2, 3, 5])
    assert parked(robot, traj, qd, B, act, pd)["ok"]
    k = len(traj.t) - 150                              # 1.5 s before t_f
    for joint, dq, dv, missed in ((B, 3e-3, 0.0, "qB_max"), (0, 2e-4, 0.0, "qA_max"),
                                  (B, 0.0, 3e-3, "qB_dot_rms")):
        q, v = traj.q.copy(), traj.v.copy()
        q[k, joint] += dq
        v[k, joint] += dv
        pk = parked(robot, dataclasses.replace(traj, q=q, v=v), qd, B, act, pd)
        assert not pk["ok"], missed
        others = {"qB_max": 2e-3, "qA_max": 1e-4, "qB_dot_rms": 5e-5}
        assert pk[missed] > others[missed]
        assert all(pk[m] <= g for m, g in others.items() if m != missed)


def test_the_two_plant_integrators_give_the_same_run(paper_run, paper_params):
    # dopri5 (error-controlled, 7 model evaluations a period) against RK4 at 1 ms (40):
    # measured 3.9e-9 rad apart over the 35 s, the same landing (issue: within 1e-6)
    other = "rk4" if paper_params["sim.integrator"] == "dopri5" else "dopri5"
    alt = run_offline(paper_params.updated({"sim.integrator": other}))
    assert np.max(np.abs(alt.traj.q - paper_run.traj.q)) < 1e-7
    assert alt.result["phase2"]["landed_at"] == paper_run.result["phase2"]["landed_at"]
    assert alt.result["converged"] is paper_run.result["converged"] is True


def test_paper_law_runs_and_reports_nonconvergence(paper_params):
    out = run_offline(paper_params.updated({"phase2.law": "paper"}))
    r = out.result
    assert r["converged"] is False
    assert r["errors"]["qB"] > 1e-2        # honest: it hunts and does not land
    assert np.isfinite(out.traj.q).all()


@pytest.mark.parametrize("overrides", [
    {"fault.time": 1.5},
    {"fault.time": 4.0},
    {"scenario.p_desired": [0.5249, 0.2958, -0.4034]},
    {"scenario.p_desired": [0.7311, 0.0528, -0.3697]},
    {"robot.tool_mass": 0.5},
    {"robot.tool_mass": 1.0},
    {"robot.viscous": [0.0, 0.0, 0.0, 0.0, 5e-5, 0.0]},     # unmodelled friction on q5
])
def test_other_inputs_converge(paper_params, overrides):
    out = run_offline(paper_params.updated(overrides))
    r = out.result
    assert r["replan"]["success"], r["replan"]["message"]
    assert r["errors"]["qB"] <= 2e-3 and r["errors"]["qB_dot"] <= 5e-5, r["errors"]
    assert r["errors"]["p_mm"] <= 0.5


def test_sensor_noise_paper_scenario_meets_the_goals_as_the_readme_says(paper_params):
    """1e-6 rad / 1e-5 rad/s sensor noise (seed 0): with the controller's Kalman filter the
    paper scenario meets every goal (README, Results); before the filter |qdot5| ended at
    5.8e-5 rad/s, just over the 5e-5 goal."""
    r = run_offline(paper_params.updated({"sim.noise_position": 1e-6,
                                          "sim.noise_velocity": 1e-5})).result
    e = r["errors"]
    assert r["replan"]["success"] and r["fault"]["detection_delay"] == pytest.approx(0.01)
    assert r["recovered"], e
    assert e["qB"] <= 2e-3 and e["qB_dot"] <= 5e-5 and e["p_mm"] <= 0.5, e


@pytest.mark.parametrize("joint", [2, 3])
def test_unrecoverable_joint_gives_clear_reason(paper_params, joint):
    out = run_offline(paper_params.updated({"fault.joint": joint, "scenario.t_final": 3.5}))
    rr = out.result["replan"]
    assert rr["success"] is False and rr["reason"] == "not_recoverable"
    assert "never vertical" in rr["message"]
    assert out.controller.phase is Phase.HOLDING


def test_bad_parameters_are_named():
    with pytest.raises(ParameterError, match="phase2.cycle"):
        Params.defaults().updated({"phase2.cycle": -1.0})
    with pytest.raises(ParameterError, match="fault.mode"):
        Params.defaults().updated({"fault.mode": "melted"})
    with pytest.raises(ParameterError, match="scenario.q0"):
        Params.defaults().updated({"scenario.q0": [0.0, 1.0]})
    with pytest.raises(ParameterError, match="nonsense"):
        Params.defaults().updated({"nonsense": 1})


def test_params_file_matches_defaults_and_loads():
    p = load(CONFIG)
    assert p["phase2.law"] == "predictive" and p["fault.joint"] == 5


def test_cli_writes_result_and_figures(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "ftc_core.cli", "--params-file", CONFIG, "--out", str(out),
           "--set", "scenario.t_final=3.0", "--quiet"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    r = json.loads((out / "result.json").read_text())
    for key in ("q_desired", "p_desired", "t_final", "q_final", "qdot_final", "p_final",
                "tool_offset", "fault", "phase2", "tau_peak", "converged"):
        assert key in r
    assert len(r["q_desired"]) == 6 and len(r["tool_offset"]) == 3
    assert r["fault"]["detected_at"] == pytest.approx(2.51)
    for f in ("fig4_joint1_phase1.png", "fig8_joint5_phase2.png", "fig10_qdot_kT.png"):
        assert (out / f).stat().st_size > 1000


def test_cli_bad_parameter_is_a_clear_error(tmp_path):
    cmd = [sys.executable, "-m", "ftc_core.cli", "--params-file", CONFIG, "--out",
           str(tmp_path), "--set", "phase1.duration=0"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "phase1.duration" in res.stderr and "Traceback" not in res.stderr
