"""Robust recovery (issue 10): the controller's Kalman filter, the phase-2 law's hysteresis,
staged landing, no excursion near the target, and the settle time that never leaves the free
link spinning."""

from __future__ import annotations

import numpy as np
import pytest

from ftc_core import build
from ftc_core.estimator import (CoupledJointStateEstimator, EstimatorConfig,
                                JointStateEstimator)
from ftc_core.hold_prediction import rk4_hold
from ftc_core.scenario import run_offline

NOISE = {"sim.noise_position": 1e-6, "sim.noise_velocity": 1e-5}


FILTERS = [JointStateEstimator, CoupledJointStateEstimator]


@pytest.mark.parametrize("cls", FILTERS)
def test_the_filter_is_the_identity_without_sensor_noise(paper_params, cls):
    est = cls(build.model_robot(paper_params), 0.01, EstimatorConfig())
    q, v = np.arange(6) * 0.1, np.arange(6) * 0.01
    for _ in range(3):
        q_e, v_e = est.update(q, v, np.ones(6))
        assert np.array_equal(q_e, q) and np.array_equal(v_e, v)
    cfg = build.estimator_config(paper_params)
    assert not cfg.enabled
    assert build.estimator_config(paper_params.updated(NOISE)) == EstimatorConfig(
        1e-6, 1e-5, paper_params["estimator.accel_std"], paper_params["estimator.accel_relative"],
        coupled=True, adapt_min=0.005)


def _filter_errors(paper_params, amplitude: float, n: int = 400, cls=JointStateEstimator):
    """The model's own trajectory under gravity-compensating torque plus a sine of
    ``amplitude`` N m on joint 1, measured with 1e-6 rad / 1e-5 rad/s noise: the filter's
    and the raw measurement's velocity errors after the filter's start-up."""
    robot = build.model_robot(paper_params)
    h = 0.01
    rng = np.random.default_rng(4)
    q, v = np.array(paper_params["scenario.q0"]), np.zeros(6)
    est = cls(robot, h, EstimatorConfig(1e-6, 1e-5))
    err_v, err_q, raw_v = [], [], []
    tau_held = np.zeros(6)              # the torque held over the interval that ended at k
    for k in range(n):
        q_m = q + rng.normal(0, 1e-6, 6)
        v_m = v + rng.normal(0, 1e-5, 6)
        q_e, v_e = est.update(q_m, v_m, tau_held)
        if k > 50:
            err_v.append(v_e - v)
            err_q.append(q_e - q)
            raw_v.append(v_m - v)
        tau_held = robot.gravity(q) + np.array(
            [amplitude * np.sin(2 * np.pi * k * h), 0, 0, 0, 0, 0])
        q, v = rk4_hold(robot, q, v, tau_held, h, 10)
    return np.array(err_v), np.array(err_q), np.array(raw_v)


@pytest.mark.parametrize("cls", FILTERS)
def test_the_filter_smooths_a_held_arm_and_follows_a_moving_one(paper_params, cls):
    # held still (where the landing is judged): most of the velocity noise is gone
    err_v, err_q, raw_v = _filter_errors(paper_params, 0.0, cls=cls)
    assert err_v.std(axis=0).max() < 0.3 * raw_v.std(axis=0).min()
    assert np.abs(err_q).max() < 5e-6
    # moving (~0.3 rad/s^2): it follows without lag and is no worse than the sensor
    err_v, err_q, raw_v = _filter_errors(paper_params, 0.5, cls=cls)
    assert np.abs(err_v.mean(axis=0)).max() < 2e-6
    assert err_v.std(axis=0).max() < 1.1 * raw_v.std(axis=0).max()


def _adapted_scale(paper_params, model_mass_scale: float) -> np.ndarray:
    """The coupled filter's learnt process-noise scale after 8 s of a moving arm (a sine of
    0.5 N m on joint 1 over the model's gravity compensation), the model's masses scaled."""
    model = build.model_robot(paper_params.updated({"model.mass_scale": [model_mass_scale] * 6}))
    truth = build.plant_robot(paper_params)
    h, rng = 0.01, np.random.default_rng(5)
    est = CoupledJointStateEstimator(model, h, EstimatorConfig(1e-5, 1e-4, adapt_min=0.1,
                                                               coupled=True))
    q, v, tau_held = np.array(paper_params["scenario.q0"]), np.zeros(6), np.zeros(6)
    for k in range(800):
        est.update(q + rng.normal(0, 1e-5, 6), v + rng.normal(0, 1e-4, 6), tau_held)
        tau_held = model.gravity(q) + np.array([0.5 * np.sin(2 * np.pi * k * h), 0, 0, 0, 0, 0])
        q, v = rk4_hold(truth, q, v, tau_held, h, 10)
    return est.scale


def test_the_coupled_filter_learns_how_good_the_model_is(paper_params):
    """An exact model's innovations are the sensors' alone: the process noise goes down to
    adapt_min on every joint.  Masses 20 % off: the shoulder's and elbow's predictions (they
    carry the gravity) miss by ~20 % of their accelerations and their scale stays at 1, no
    joint's near the floor (a filter that trusted the model lost phase 2)."""
    exact = _adapted_scale(paper_params, 1.0)
    assert exact.max() < 0.15, exact          # at the floor, give or take one noisy sample
    off = _adapted_scale(paper_params, 0.8)
    assert off[1:3].min() > 0.9 and off.min() > 0.4, off


def _held_velocity_error(paper_params, disturbance_time: float) -> float:
    """rms velocity error of the coupled filter over the last 3 s of 8 s holding the arm
    still, its model's masses 20 % off: the torque holding the arm is the truth's gravity, and
    the filter is told the model's gravity error d = g_model - g as a disturbance estimate
    would give it (observe_disturbance), or not."""
    model = build.model_robot(paper_params.updated({"model.mass_scale": [0.8] * 6}))
    truth = build.plant_robot(paper_params)
    h, rng = 0.01, np.random.default_rng(7)
    est = CoupledJointStateEstimator(model, h, EstimatorConfig(
        1e-5, 1e-4, adapt_min=0.005, coupled=True, disturbance_time=disturbance_time))
    q = np.array(paper_params["scenario.q0"])
    v, errs = np.zeros(6), []
    tau = truth.gravity(q)
    for k in range(800):
        est.observe_disturbance(model.gravity(q) - tau)
        _, v_e = est.update(q + rng.normal(0, 1e-5, 6), v + rng.normal(0, 1e-4, 6), tau)
        if k >= 500:
            errs.append(v_e - v)
        q, v = rk4_hold(truth, q, v, tau, h, 10)
    return float(np.sqrt(np.mean(np.square(errs))))


def test_the_filter_takes_in_the_models_torque_error_when_asked(paper_params):
    """Masses 20 % off: the model's prediction of a held arm is off by M^-1 (g - g_model),
    so the filter, its process noise kept high by the innovations, passes the sensors' noise
    through (1.5e-4 rad/s rms, above the sensor's 1e-4); with the model's torque error taken
    into the prediction it smooths again (6.8e-6)."""
    bare, told = _held_velocity_error(paper_params, 0.0), _held_velocity_error(paper_params, 1.0)
    assert bare > 1e-4 and told < 0.1 * bare, (bare, told)


def test_a_noisy_paper_scenario_lands_with_the_filter_and_not_without(paper_params):
    """1e-6 rad / 1e-5 rad/s sensor noise: raw measurements make the held joints jitter
    (~3e-5 rad/s) and, through the coupling, the free link at ~1e-4 rad/s, over the goal."""
    p = paper_params.updated(NOISE)
    out = run_offline(p)
    r = out.result
    assert r["recovered"], r["errors"]
    assert r["errors"]["qB_dot"] <= 5e-5 and r["errors"]["qB"] <= 2e-3
    raw = run_offline(p.updated({"estimator.position_std": 0.0,
                                 "estimator.velocity_std": 0.0}))
    # judged over the last 3 s, not on one sample at t_f (since the decisions use the free
    # joint's momentum, the raw run lands too, and its t_f sample may fall inside the goal)
    def jitter(o):
        return float(np.std(o.traj.v[o.traj.t > 32.0, 4]))
    assert jitter(out) < 5e-5 < jitter(raw), (jitter(out), jitter(raw))


def _law(paper_params):
    ctrl = build.controller(paper_params, build.model_robot(paper_params))
    q = np.array(paper_params["scenario.q0"])
    ctrl.on_fault(4, 2.5, q, np.zeros(6))
    return ctrl.law


def test_a_landed_law_holds_through_noise_inside_the_release_band(paper_params):
    law = _law(paper_params)
    cfg, tn = law.cfg, law.tuning
    assert law.decide(20.0, law.qB_d + 0.5 * cfg.tol_q, 0.5 * cfg.tol_w)[0].kind == "hold"
    assert law.landed
    # an estimate just over the landing tolerance (noise) does not start a touch-up
    wobble = 0.5 * (1 + tn.release_tol_w) * cfg.tol_w
    assert law.decide(21.0, law.qB_d + 0.5 * cfg.tol_q, wobble)[0].kind == "hold"
    assert law.landed
    # out of the band (a real drift) the landed law acts again
    law.decide(22.0, law.qB_d + 2 * tn.hold_tol_q * cfg.tol_q, 0.0)
    assert not law.landed


def test_no_excursion_is_started_near_the_target(paper_params):
    """A small residual on the side the coupling cannot brake near q_B^d: before, the law
    sped the link up to the approach speed to come round again (a tool-mass campaign run:
    from 4e-5 rad / 1.3e-4 rad/s it ended 1.2 rad off, spinning at 0.3 rad/s)."""
    law = _law(paper_params)
    w = -law.s_a * 1.3e-4               # the far side: no cycle brakes it here
    segs = law.decide(17.5, law.qB_d + 4e-5, w)
    assert all(s.v_max < 0.1 for s in segs), segs
    if segs[0].v_max > 0:               # a cycle: only if it does not speed the link up
        assert abs(law.predict(law.qB_d + 4e-5, w, segs[0].v_max)[1]) <= abs(w)


def test_past_the_settle_time_the_law_only_brakes(paper_params):
    p = paper_params.updated({"phase2.settle_time": 10.0})
    ctrl = build.controller(p, build.model_robot(p))
    ctrl.on_fault(4, 2.5, np.array(p["scenario.q0"]), np.zeros(6))
    law = ctrl.law
    assert law.settle_at == pytest.approx(p["scenario.t_final"] - 10.0)
    t = law.settle_at + 0.5
    for qB in np.linspace(0, 2 * np.pi, 13):
        for w in (-0.4, -0.05, 0.05, 0.4):
            law.note = ""
            for s in law.decide(t, qB, w):
                if s.v_max > 0:           # braking, or a landing: never faster than now
                    q1, w1 = law.predict(qB, w, s.v_max, max(s.t0 - t, 0.0))
                    assert abs(w1) < abs(w), (qB, w, s)
            assert "not landed by" in law.note or any(s.kind == "landing"
                                                      for s in law.decide(t, qB, w))


def test_a_run_that_cannot_land_ends_slower_than_phase_2_found_it(paper_params):
    """t_f = 14 s is too short to land (the paper scenario lands at ~22 s): from settle_at
    = 8 s on the law only brakes; the link ends slower than at phase 2's start, and
    result.json says why."""
    r = run_offline(paper_params.updated({"scenario.t_final": 14.0})).result
    assert not r["converged"]
    p2 = r["phase2"]
    assert "not landed by" in p2["note"] and p2["landed_at"] is None
    assert r["errors"]["qB_dot"] < 0.5 * p2["qdot_B_at_start"], (r["errors"], p2)


def test_the_settle_note_reaches_diagnostics_and_back(paper_params):
    from ftc_ros.mapping import summary_from_values, summary_to_values
    out = run_offline(paper_params.updated({"scenario.t_final": 14.0}))
    s = out.controller.summary()
    assert s.note and s.phase2_start_speed is not None
    vals = {k: str(v) if not isinstance(v, (list, np.ndarray)) else
            "[" + ", ".join(repr(float(x)) for x in v) + "]"
            for k, v in summary_to_values(s).items()}
    back = summary_from_values(vals)
    assert back.note == s.note
    assert back.phase2_start_speed == pytest.approx(s.phase2_start_speed)


ENCODER = {"sim.noise_position": 1e-5, "sim.noise_velocity": 1e-4, "sim.noise_seed": 5}


def test_thresholds_hold_under_encoder_class_noise(paper_params):
    """1e-5 rad / 1e-4 rad/s: the residual noise on joint 1 alone is ~0.04 N m (M_11 ~ 3 kg
    m^2 through the momentum), near its 0.05 N m threshold.  Each threshold adds 6 std of
    the noise-made residual: no false failure in a run without one, the real one found."""
    quiet = run_offline(paper_params.updated({**ENCODER, "fault.joint": 0,
                                              "scenario.t_final": 8.0}))
    assert quiet.detection is None, quiet.result["detections"]
    bare = run_offline(paper_params.updated({**ENCODER, "fault.joint": 0,
                                             "scenario.t_final": 8.0,
                                             "detector.noise_margin": 0.0}))
    assert bare.detection is not None          # without the margin the noise trips it
    out = run_offline(paper_params.updated({**ENCODER, "scenario.t_final": 4.0}))
    d = out.detection
    assert d is not None and d.joint == 4 and d.mode == "free_swinging"
    assert d.time - 2.5 <= 0.03 + 1e-9


# ------------------------------------------------------------------ quantized encoders
QUANT = 2 * np.pi / 2**18      # an 18-bit encoder


def test_a_quantized_encoder_rounds_q_and_differences_it_for_qdot():
    from ftc_core.arm import SensorModel
    s = SensorModel(quantization=QUANT, period=0.01)
    q0, q1 = np.array([0.1, -2.0]), np.array([0.1003, -2.0004])
    a, va = s.read(q0, np.array([0.5, 0.0]))
    b, vb = s.read(q1, np.array([9.0, 9.0]))      # the tachometer value is not used
    assert np.allclose(a / QUANT, np.round(a / QUANT), atol=1e-9)
    assert np.all(np.abs(a - q0) <= QUANT / 2 + 1e-15)
    assert np.array_equal(va, [0.5, 0.0])         # the first reading: the initial velocity
    assert np.allclose(vb, (b - a) / 0.01, atol=1e-12)
    sq, sv = s.noise_std()
    assert sq == pytest.approx(QUANT / np.sqrt(12)) and sv == pytest.approx(
        np.sqrt(2) * QUANT / np.sqrt(12) / 0.01)


def test_quantized_failure_is_isolated_without_a_false_second_failure(paper_params):
    """A differenced velocity lags by half a sample: fed to the momentum observer as if it
    were a tachometer's, the phase-2 torque steps of joint 1 make a false failure (joint_1 at
    5.01 s, residual 8.6 N m over a 4.5 N m threshold); shifting the torque integral by half
    a sample (differenced=True) leaves joint 5, detected within 30 ms, and nothing else."""
    from ftc_core.detector import FaultIsolator, MomentumObserver
    p = paper_params.updated({"sim.quantization": QUANT, "scenario.t_final": 12.0})
    out = run_offline(p)
    assert [d["joint"] for d in out.result["detections"]] == ["joint_5"]
    assert out.result["fault"]["detection_delay"] <= 0.030 + 1e-9
    tr = out.traj
    _, iso_ref = build.detector(p, build.model_robot(p))
    found = {}
    for differenced in (True, False):
        obs = MomentumObserver(build.model_robot(p), p["detector.gain"],
                               *build.sensor_model(p).noise_std(), differenced=differenced)
        iso = FaultIsolator(iso_ref.thresholds, 1, p["detector.relative_threshold"],
                            p["detector.noise_margin"])
        tau = np.zeros(6)
        for k in range(len(tr.t)):
            r = obs.update(tr.t[k], tr.q_measured[k], tr.v_measured[k], tau)
            iso.update(tr.t[k], r, tau, obs.noise_std)
            tau = tr.tau_cmd[k]
        found[differenced] = [(d.joint, round(d.time, 2)) for d in iso.detections]
    assert found[True] == [(4, 2.52)]
    assert len(found[False]) > 1 or found[False][0][0] != 4


@pytest.mark.parametrize("growth", [2.0, 4.0])
def test_a_differenced_residual_is_classified_on_the_torque_it_refers_to(paper_params, growth):
    """Joint 5 fails free-swinging at 0.5 s and, one sample before its residual trips, its
    command grows (a controller answering the link's motion).  A differenced velocity's
    residual is the error of the mean of the last two commands: -r / (that mean) ~ 1, free
    swinging; judged on the newest command alone, at the trip sample only (no settling
    window), it read torque_loss (two campaign draws of the quantized encoder, -r/tau 0.64
    and 0.69)."""
    from ftc_core.detector import judge
    p = paper_params.updated({"sim.quantization": QUANT, "fault.time": 0.5})
    found = {}
    for way in ("judge", "newest"):
        arm, model = build.simulated_arm(p), build.model_robot(p)
        obs, iso = build.detector(p, model)
        tau, d = np.zeros(6), None
        while d is None and arm.t < 1.0:
            m = arm.measure()
            if way == "judge":
                _, d = judge(obs, iso, m.t, m.q, m.v, tau)
            else:
                iso.settle_samples = 0
                d = iso.update(m.t, obs.update(m.t, m.q, m.v, tau), tau, obs.noise_std)
            tau = model.gravity(m.q)
            if m.t > 0.5:
                tau[4] *= growth
            arm.step(tau)
        found[way] = (d.joint, round(d.time, 2), d.mode)
    assert found["judge"] == (4, 0.52, "free_swinging")
    assert found["newest"] == (4, 0.52, "torque_loss")


def test_the_filter_ignores_a_differenced_velocity(paper_params):
    p = paper_params.updated({"sim.quantization": QUANT})
    e = build.estimator_config(p)
    assert e.position_std == pytest.approx(QUANT / np.sqrt(12))
    assert e.velocity_std == build.DIFFERENCED_VELOCITY_STD


def test_the_coupled_filter_reads_a_quantized_encoder_as_a_cell(paper_params):
    """A 2 pi / 2^18 encoder on an arm moving at up to 0.4 rad/s (a sine of 2 N m on joint 1
    over gravity compensation): the velocity from rounded positions.  Joint by joint, with
    the rounding taken as white noise, the filter follows the differenced readings (4.7e-4
    rad/s rms on joint 1); the coupled filter keeps its model's prediction while the reading's
    cell holds it (4.8e-5)."""
    import dataclasses
    from ftc_core.estimator import joint_state_estimator
    p = paper_params.updated({"sim.quantization": QUANT})
    model = build.model_robot(p)
    cfg = build.estimator_config(p)
    assert cfg.coupled and cfg.quantization == QUANT
    rms = {}
    for coupled in (True, False):
        est = joint_state_estimator(model, 0.01, dataclasses.replace(cfg, coupled=coupled))
        sensor = build.sensor_model(p)
        q, v, tau, err = np.array(p["scenario.q0"]), np.zeros(6), np.zeros(6), []
        for k in range(600):
            _, v_e = est.update(*sensor.read(q, v), tau)
            if k >= 100:
                err.append(v_e - v)
            tau = model.gravity(q) + np.array([2.0 * np.sin(np.pi * k * 0.01), 0, 0, 0, 0, 0])
            q, v = rk4_hold(model, q, v, tau, 0.01, 10)
        rms[coupled] = np.sqrt(np.mean(np.square(err), axis=0))
    ratio = rms[True] / rms[False]
    assert ratio.max() < 0.8 and ratio[0] < 0.2, ratio


def test_encoder_noise_on_the_paper_scenario_jitters_half_as_much_with_the_coupled_filter(
        paper_params):
    """1e-5 rad / 1e-4 rad/s: joint by joint, the held joints' position errors (2e-6 rad) are
    a gravity torque on the landed link its filter cannot see (dg_B/dq_A / M_BB ~ 40 s^-2);
    coupled and with the process noise learnt, the free link's speed over the last 3 s is
    half as large (seeds 0-2: 2.4-3.6e-5 rad/s against 5.7-7.6e-5)."""
    p = paper_params.updated({"sim.noise_position": 1e-5, "sim.noise_velocity": 1e-4,
                              "sim.noise_seed": 1})
    def jitter(o):
        return float(np.std(o.traj.v[o.traj.t > 32.0, 4]))
    coupled = run_offline(p)
    per_joint = run_offline(p.updated({"estimator.coupled": False}))
    assert coupled.result["recovered"], coupled.result["errors"]
    assert jitter(coupled) < 4.5e-5 and jitter(per_joint) > 1.5 * jitter(coupled), (
        jitter(coupled), jitter(per_joint))


# an encoder-noise campaign draw (robustness.yaml, seed 11, index 13) that the earlier
# defaults (adapt_min 0.1, hold_pole 0.9) held at 6.6e-5 rad/s at t_f
ENCODER_DRAW = {"fault.time": 2.37, "scenario.p_desired": [0.384232, 0.502323, -0.389104],
                "sim.noise_position": 1e-5, "sim.noise_velocity": 1e-4,
                "sim.noise_seed": 19685}


def test_a_confident_filter_lets_the_held_joints_keep_their_stiff_pole(paper_params):
    """The filter's process-noise floor 0.005 (not 0.1) and the held joints' pole left at
    0.5 (not softened to 0.9): the landed link's gravity torque from the held joints'
    position errors halves, and so does its speed over the last 3 s (this draw: 9.8e-6
    rad/s rms against 3-4e-5; on the 40 encoder-noise draws of seeds 11 and 12 a median
    1.6-1.8e-5 against 3.7-4.1e-5)."""
    p = paper_params.updated(ENCODER_DRAW)
    def jitter(o):
        return float(np.sqrt(np.mean(o.traj.v[o.traj.t > 32.0, 4] ** 2)))
    new = run_offline(p)
    old = run_offline(p.updated({"estimator.adapt_min": 0.1, "control.hold_pole": 0.9}))
    assert new.result["recovered"], new.result["errors"]
    assert not old.result["converged"], old.result["errors"]
    assert "gravity hold from" in new.result["phase2"]["note"]
    assert jitter(new) < 2e-5 and jitter(old) > 2 * jitter(new), (jitter(new), jitter(old))


def test_com_error_moves_only_the_models_coms_within_the_bound(paper_params):
    p = paper_params.updated({"model.com_error": 0.01, "model.com_error_seed": 3})
    truth, model = build.plant_robot(p), build.model_robot(p)
    exact = build.model_robot(paper_params)
    d = [np.linalg.norm(model.model.inertias[j].lever - exact.model.inertias[j].lever)
         for j in range(1, 7)]
    assert max(d) <= 0.01 + 1e-12 and min(d) > 0
    assert all(np.array_equal(truth.model.inertias[j].lever, exact.model.inertias[j].lever)
               for j in range(1, 7))
    assert all(model.model.inertias[j].mass == exact.model.inertias[j].mass for j in range(1, 7))
    again = build.model_robot(p)       # the same seed, the same model
    assert all(np.array_equal(again.model.inertias[j].lever, model.model.inertias[j].lever)
               for j in range(1, 7))


def test_com_uncertainty_keeps_the_isolator_from_false_failures(paper_params):
    """COMs off by up to 1 cm make gravity-torque errors the relative threshold does not
    cover (20 of 20 campaign runs tripped before the failure); the COM margin
    (detector.com_uncertainty, default model.com_error) isolates joint 5 and nothing else."""
    base = {"model.com_error": 0.01, "model.com_error_seed": 11, "scenario.t_final": 6.0}
    with_margin = run_offline(paper_params.updated(base)).result
    assert [d["joint"] for d in with_margin["detections"]] == ["joint_5"]
    assert with_margin["fault"]["detection_delay"] <= 0.2
    without = run_offline(paper_params.updated({**base, "detector.com_uncertainty": 0.0})).result
    first = without["detections"][0]
    assert first["joint"] != "joint_5" or first["time"] < 2.5


def test_a_crawl_that_friction_stops_short_is_sent_round(paper_params):
    """A campaign draw (robustness.yaml, seed 12, viscous friction 7.9e-5 N m s/rad): phase
    2 found the link crawling toward q_B^d at 0.034 rad/s where the coupling can only brake
    it, and coasted 24 s; the identified decay stopped it 0.37 rad short.  A crawl whose
    coast ends short is now treated as one at rest (a cycle the way the coupling pushes, and
    round), and lands."""
    p = paper_params.updated({"fault.time": 3.86, "robot.viscous": [0, 0, 0, 0, 7.9e-05, 0],
                              "scenario.p_desired": [0.564644, 0.303561, -0.39884]})
    out = run_offline(p)
    e = out.result["errors"]
    assert out.result["phase2"]["landed_at"] is not None
    assert e["qB"] <= 2e-3 and e["qB_dot"] <= 5e-5 and e["p_mm"] <= 0.5
