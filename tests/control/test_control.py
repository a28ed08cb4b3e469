"""Tracking controller with wrench compensation (SPEC §3, corrected eq. 7-8)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerowrench.control.tracking import SEED_GAINS, ControllerGains, controller_step
from aerowrench.control.trajectories import Helix, Hover
from aerowrench.errors import ParameterError
from aerowrench.plant.disturbances import Box, PointForce
from aerowrench.rotations import quat_from_rpy, quat_to_rotmat
from aerowrench.sensors import PERFECT
from aerowrench.sim.harness import SimConfig, simulate
from aerowrench.vehicle import SEED, rotor_wrench

Z3 = np.zeros(3)
Q1 = np.array([1.0, 0.0, 0.0, 0.0])
EYE6 = np.eye(6)


def pos_err(log):
    p = log[["true_p_W_x", "true_p_W_y", "true_p_W_z"]].to_numpy()
    r = log[["ref_p_W_x", "ref_p_W_y", "ref_p_W_z"]].to_numpy()
    return np.linalg.norm(p - r, axis=1)


def test_hover_command_closed_form():
    """On the reference at rest: T = m g, m_B = 0, every rotor at the hover speed (1e-12)."""
    T, m_B, om, R_d = controller_step(Z3, Z3, Z3, 0.0, Z3, Z3, Q1, Z3, Z3, Z3, SEED, SEED_GAINS)
    assert T == pytest.approx(SEED.mass * SEED.g, rel=1e-12)
    np.testing.assert_allclose(m_B, 0.0, atol=1e-12)
    np.testing.assert_allclose(om, SEED.hover_omega, rtol=1e-12)
    np.testing.assert_allclose(R_d, np.eye(3), atol=1e-12)


def test_compensation_terms_are_subtracted_exactly():
    """eq. 7-8: f_cmd gets -f̂_ext_W, m_B gets -m̂_ext_B; switched off they are ignored."""
    f_hat = np.array([0.0, 0.0, 0.7])  # a downward push (NED): needs 0.7 N more thrust
    m_hat = np.array([0.01, -0.02, 0.003])
    T, m_B, _, _ = controller_step(Z3, Z3, Z3, 0.0, Z3, Z3, Q1, Z3, f_hat, m_hat, SEED, SEED_GAINS)
    assert T == pytest.approx(SEED.mass * SEED.g + 0.7, rel=1e-12)
    np.testing.assert_allclose(m_B, -m_hat, atol=1e-15)
    off = dataclasses.replace(SEED_GAINS, compensate_force=False, compensate_torque=False)
    T, m_B, _, _ = controller_step(Z3, Z3, Z3, 0.0, Z3, Z3, Q1, Z3, f_hat, m_hat, SEED, off)
    assert T == pytest.approx(SEED.mass * SEED.g, rel=1e-12)
    np.testing.assert_allclose(m_B, 0.0, atol=1e-15)


def test_attitude_error_is_geometric_vee():
    """e_R = ½ vee(R_dᵀR - RᵀR_d): a small roll error φ about x gives m_B = -J kR φ e1 (1 %)."""
    phi = 1e-3
    q = quat_from_rpy(np.array([phi, 0.0, 0.0]))
    _, m_B, _, _ = controller_step(Z3, Z3, Z3, 0.0, Z3, Z3, q, Z3, Z3, Z3, SEED, SEED_GAINS)
    expected = -SEED.J[0, 0] * SEED_GAINS.kR[0] * phi
    assert m_B[0] == pytest.approx(expected, rel=1e-2)
    assert abs(m_B[1]) < 1e-3 * abs(expected) and abs(m_B[2]) < 1e-3 * abs(expected)


@pytest.mark.parametrize("tilt_deg", [60.0, 30.0, 10.0])
def test_tilt_limit_in_controller(tilt_deg):
    """A huge position error in any direction never asks for more than max_tilt (1e-12 rad)."""
    g = dataclasses.replace(SEED_GAINS, max_tilt=math.radians(tilt_deg))
    rng = np.random.default_rng(1)
    P = rng.normal(0, 100.0, (200, 3))
    V = rng.normal(0, 20.0, (200, 3))
    q = np.broadcast_to(Q1, (200, 4))
    T, m_B, om, R_d = controller_step(np.zeros((200, 3)), np.zeros((200, 3)), np.zeros((200, 3)),
                                      np.zeros(200), P, V, q, np.zeros((200, 3)),
                                      np.zeros((200, 3)), np.zeros((200, 3)), SEED, g)
    tilt = np.arccos(np.clip(R_d[:, 2, 2], -1, 1))
    assert tilt.max() <= math.radians(tilt_deg) + 1e-12
    assert np.all(T >= 0)
    # vertical first: the lift never falls below min_lift·m·g (upright vehicle: thrust = lift)
    assert T.min() >= g.min_lift * SEED.mass * SEED.g * (1 - 1e-12)
    assert np.all((om >= SEED.omega_min) & (om <= SEED.omega_max))


@pytest.mark.parametrize("tilt_deg", [60.0, 30.0])
def test_tilt_limit_in_closed_loop(tilt_deg):
    """Start 36 m from the reference: the true tilt stays below max_tilt + 1° (6 s run)."""
    g = dataclasses.replace(SEED_GAINS, max_tilt=math.radians(tilt_deg))
    cfg = SimConfig(duration=6.0, sensors=PERFECT, controller_gains=g,
                    initial_position=(30.0, -20.0, 0.0))
    log = simulate(SEED, Hover(), [], cfg, noise_covariance=EYE6).log
    q = log[["true_q_WB_w", "true_q_WB_x", "true_q_WB_y", "true_q_WB_z"]].to_numpy()
    tilt = np.degrees(np.arccos(np.clip(quat_to_rotmat(q)[:, 2, 2], -1, 1)))
    assert tilt.max() <= tilt_deg + 1.0, f"max tilt {tilt.max():.2f}° vs limit {tilt_deg}°"
    assert tilt.max() > 0.8 * tilt_deg, "the limit was actually reached"


def test_compensation_reduces_hover_error_under_5N_push_tenfold():
    """Seed preset, realistic sensors, 5 N push (world x, at the CoM) from t = 1 s to 15 s.

    Steady state = mean position error over the last 3 s. Off: the position loop alone holds
    the push, e = F/(m k_p,x) = 5/(0.5·2) = 5 m (checked to 3 %). On: at least 10× smaller.
    """
    push = [PointForce((5.0, 0.0, 0.0), profile=Box(1.0), kind="wind")]
    runs = {}
    for comp in (True, False):
        g = dataclasses.replace(SEED_GAINS, compensate_force=comp, compensate_torque=comp)
        cfg = SimConfig(duration=15.0, controller_gains=g, seed=3)
        log = simulate(SEED, Hover(), push, cfg).log
        t = log["t"].to_numpy()
        runs[comp] = pos_err(log)[t >= 12.0].mean()
    assert runs[False] == pytest.approx(5.0 / (SEED.mass * 2.0), rel=0.03)
    assert runs[True] * 10 <= runs[False], f"on {runs[True]:.4f} m vs off {runs[False]:.4f} m"
    assert runs[True] < 0.1


@pytest.mark.parametrize(
    "kw",
    [dict(kp=(-2.0, 2.0, 4.0)), dict(kv=0.0), dict(kR=(100.0, -1.0, 100.0)),
     dict(kw=float("nan")), dict(max_tilt=0.0), dict(max_tilt=math.pi / 2), dict(min_lift=0.0)],
)
def test_invalid_gains_raise(kw):
    with pytest.raises(ParameterError):
        ControllerGains(**kw)


def test_sampled_loop_stability_boundary_closed_form():
    """PD on a double integrator with ZOH at period h is stable iff k_p > 0 and
    k_p h/2 < k_d < 2/h (Jury). At h = 0.01 s: k_d < 200 /s and k_p < 200·k_d /s²."""
    h = 0.01
    ControllerGains(kR=100.0, kw=199.0).check_rate(h)
    with pytest.raises(ParameterError, match="kR/kw"):
        ControllerGains(kR=100.0, kw=201.0).check_rate(h)
    ControllerGains(kR=1990.0, kw=10.0).check_rate(h)
    with pytest.raises(ParameterError, match="kR/kw"):
        ControllerGains(kR=2010.0, kw=10.0).check_rate(h)
    with pytest.raises(ParameterError, match="kp/kv"):
        ControllerGains(kp=(2.0, 2.0, 900.0), kv=(4.0, 4.0, 4.0)).check_rate(h)
    SEED_GAINS.check_rate(h)  # the seed's gains at the seed's rate
    with pytest.raises(ParameterError, match="dt_control"):
        SEED_GAINS.check_rate(0.5)


def test_simconfig_rejects_gains_unstable_at_its_control_rate():
    g = ControllerGains(kR=(5e4, 5e4, 5e4), kw=(300.0, 300.0, 300.0))
    with pytest.raises(ParameterError) as ei:
        SimConfig(duration=1.0, controller_gains=g)
    assert "kR/kw" in ei.value.field
    # the same gains are stable at a 1 kHz control rate (k_d < 2/h = 2000, k_p < 2 k_d/h)
    SimConfig(duration=1.0, dt_control=1e-3, controller_gains=g)


def test_helix_tracking_with_perfect_sensors():
    """The seed's helix, 12 s, perfect sensors, no disturbance; error over t >= 6 s.

    Seed gains: RMSE about 0.17 m, bound 0.2 m. The seed's attitude gains (K_R = 100,
    K_w = 60 per unit inertia) give an overdamped attitude loop with a slow pole at
    s ≈ -K_R/K_w ≈ -1.7 /s, below the position loop's fast pole, and w_d = 0 is not fed
    forward, so the thrust direction lags the helix's turning acceleration. A critically
    damped attitude loop (K_R = 400, K_w = 40) tracks it to under 3 cm RMSE.
    """
    out = {}
    for name, g in (("seed", SEED_GAINS),
                    ("stiff", dataclasses.replace(SEED_GAINS, kR=(400.0,) * 3, kw=(40.0,) * 3))):
        log = simulate(SEED, Helix(), [], SimConfig(duration=12.0, sensors=PERFECT,
                                                      controller_gains=g),
                       noise_covariance=EYE6).log
        t = log["t"].to_numpy()
        e = pos_err(log)[t >= 6.0]
        out[name] = (float(np.sqrt(np.mean(e**2))), float(e.max()))
        # the helix climbs: the vehicle really followed it up (NED z negative), 0.2 + 0.2·12 m
        assert log["true_p_W_z"].iloc[-1] == pytest.approx(-(0.2 + 0.2 * 11.99), abs=0.2)
    assert out["seed"][0] < 0.20 and out["seed"][1] < 0.22, out
    assert out["stiff"][0] < 0.03 and out["stiff"][1] < 0.04, out


def test_commanded_rotor_speeds_realise_commanded_wrench():
    """Away from saturation, rotor_wrench(omega_cmd) = (T, m_B) of the controller (1e-9)."""
    q = quat_from_rpy(np.array([0.05, -0.03, 0.2]))
    T, m_B, om, _ = controller_step(np.array([0.1, -0.1, 0.05]), Z3, Z3, 0.1, Z3,
                                    np.array([0.05, 0.0, 0.0]), q, np.array([0.01, 0.0, 0.02]),
                                    Z3, Z3, SEED, SEED_GAINS)
    f_B, m_r = rotor_wrench(om, SEED)
    assert -f_B[2] == pytest.approx(T, rel=1e-9)
    np.testing.assert_allclose(m_r, m_B, atol=1e-9 * T)
