"""The MuJoCo plant (issue 5): frames, the generated model, agreement with the built-in plant,
real contact with walls, poles, a moving rod and a cable payload, localisation, the CLI flag.

Requirements checked (issue 5, "what it must show"):

- contact-free helix (10 s, same controller) on both plants: positions within 1 cm;
- wall and pole contacts: estimated contact force RMSE ≤ 10 % of its mean magnitude while in
  contact (after the estimator's settling window 3/K after each onset, SPEC §8), contact detected
  within 0.1 s of every touch, no detection while free, no crash;
- localisation: median error ≤ 3 cm on the pole and wall contacts, converged within 0.5 s;
- cable payload: estimated external wrench follows MuJoCo's cable force and torque with RMSE
  ≤ 10 % of their mean magnitudes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from aerowrench.cli import main  # noqa: E402
from aerowrench.control.trajectories import Helix  # noqa: E402
from aerowrench.errors import ScenarioError  # noqa: E402
from aerowrench.experiments.runner import run_scenario  # noqa: E402
from aerowrench.experiments.scenarios import find_scenario, load_scenario  # noqa: E402
from aerowrench.plant.disturbances import Box, PointForce, Torque  # noqa: E402
from aerowrench.plant.dynamics import RigidBodyPlant, hover_state  # noqa: E402
from aerowrench.plant.mujoco import (  # noqa: E402
    Cable,
    MujocoPlant,
    Pole,
    Rod,
    Wall,
    World,
    inertia_frd_to_flu,
    mj_to_ned,
    ned_to_mj,
    quat_mj_to_ned,
    quat_ned_to_mj,
)
from aerowrench.rotations import quat_from_rpy, quat_normalize, quat_to_rotmat  # noqa: E402
from aerowrench.sensors import PERFECT  # noqa: E402
from aerowrench.sim.harness import simulate  # noqa: E402
from aerowrench.sim.metrics import edges  # noqa: E402
from aerowrench.vehicle import LARGE, SEED  # noqa: E402

XYZ = "xyz"
Z0 = np.zeros((0, 3))


def vec(log, base, comps=XYZ):
    return log[[f"{base}_{c}" for c in comps]].to_numpy()


def no_dist(S=10):
    return np.zeros((S, 0, 3)), np.zeros((S, 0, 3)), Z0, np.zeros((S, 3))


# --------------------------------------------------------------------------- frames and model


def test_frame_conversions_round_trip():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3))
    np.testing.assert_array_equal(mj_to_ned(ned_to_mj(v)), v)
    q = quat_normalize(rng.normal(size=(50, 4)))
    np.testing.assert_array_equal(quat_mj_to_ned(quat_ned_to_mj(q)), q)
    # the quaternion map is the rotation-matrix map R_mj = C R C, C = diag(1, -1, -1)
    C = np.diag([1.0, -1.0, -1.0])
    np.testing.assert_allclose(quat_to_rotmat(quat_ned_to_mj(q)), C @ quat_to_rotmat(q) @ C, atol=1e-12)
    # a body vector mapped to the world agrees in both conventions
    R, Rm = quat_to_rotmat(q), quat_to_rotmat(quat_ned_to_mj(q))
    np.testing.assert_allclose(ned_to_mj(np.einsum("nij,nj->ni", R, v)),
                               np.einsum("nij,nj->ni", Rm, ned_to_mj(v)), atol=1e-12)
    # inertia: C J C, and the angular momentum maps like a vector
    J = np.array([[0.02, 0.001, -0.002], [0.001, 0.03, 0.003], [-0.002, 0.003, 0.05]])
    np.testing.assert_allclose(inertia_frd_to_flu(inertia_frd_to_flu(J)), J)
    w = rng.normal(size=3)
    np.testing.assert_allclose(inertia_frd_to_flu(J) @ ned_to_mj(w), ned_to_mj(J @ w), atol=1e-15)
    # gravity: NED +g e3 is MuJoCo's -z
    np.testing.assert_array_equal(ned_to_mj([0.0, 0.0, 9.81]), [0.0, 0.0, -9.81])


def test_state_round_trip_through_mujoco():
    p = MujocoPlant(LARGE)
    x = np.concatenate([[1.0, -2.0, -3.0], [0.3, -0.2, 0.1], quat_from_rpy([0.2, -0.1, 2.5]),
                        [0.5, -1.0, 0.25]])
    p.reset(x, np.full(4, 500.0))
    np.testing.assert_allclose(p.state, x, atol=1e-12)
    tr = p.observe(Z0, Z0, Z0, np.zeros(3), np.zeros(0, bool), np.zeros(3))
    np.testing.assert_allclose(tr.x, x, atol=1e-12)
    np.testing.assert_allclose(p.gyro(), x[10:13], atol=1e-12)  # MuJoCo's gyro, FRD


def test_generated_model_matches_the_parameters():
    p = MujocoPlant(LARGE)
    m = p.model
    b = p._vid
    assert m.body_mass[b] == pytest.approx(LARGE.mass)
    np.testing.assert_array_equal(m.body_ipos[b], 0.0)  # body frame origin = CoM
    Ri = quat_to_rotmat(m.body_iquat[b])
    J_flu = Ri @ np.diag(m.body_inertia[b]) @ Ri.T
    np.testing.assert_allclose(inertia_frd_to_flu(J_flu), LARGE.J, atol=1e-12)
    for i, r in enumerate(LARGE.r_B):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"rotor{i}")
        np.testing.assert_allclose(mj_to_ned(m.site_pos[sid]), r, atol=1e-12)
        np.testing.assert_allclose(m.actuator_gear[i],
                                   [0, 0, 1, 0, 0, -LARGE.spin[i] * LARGE.k_m / LARGE.k_f])
    assert m.opt.gravity[2] == pytest.approx(-LARGE.g)
    assert m.opt.timestep == pytest.approx(1e-3)
    # the hull is the hull of the collision geoms: every vertex lies on a vehicle geom's surface
    mujoco.mj_forward(m, p.data)
    V = p.hull.vertices_B
    d = np.full(len(V), np.inf)
    for g in np.flatnonzero(p._vgeoms):
        pos, R = mj_to_ned(p.data.geom_xpos[g]), p.data.geom_xmat[g].reshape(3, 3)
        loc = (ned_to_mj(V - pos)) @ R  # in the geom frame (the body is at the origin, unrotated)
        s = m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            q = np.abs(loc) - s
            dist = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
        else:  # capsule along its local z
            z = np.clip(loc[:, 2], -s[1], s[1])
            dist = np.linalg.norm(loc - np.column_stack([0 * z, 0 * z, z]), axis=1) - s[0]
        d = np.minimum(d, np.abs(dist))
    assert d.max() < 1e-9


def test_hover_equilibrium_thrust_is_weight():
    p = MujocoPlant(SEED)
    x0, om0 = hover_state(SEED, (0.0, 0.0, -1.0), yaw=0.7)
    p.reset(x0, om0)
    tr = p.observe(Z0, Z0, Z0, np.zeros(3), np.zeros(0, bool), np.zeros(3))
    assert p.data.actuator_force.sum() == pytest.approx(SEED.mass * SEED.g, rel=1e-12)
    np.testing.assert_allclose(p.data.qfrc_actuator[0:3], [0, 0, SEED.mass * SEED.g], atol=1e-12)
    np.testing.assert_allclose(tr.acc_B, [0, 0, -SEED.g], atol=1e-12)  # accelerometer, FRD
    np.testing.assert_allclose(p.data.qacc, 0.0, atol=1e-9)
    for _ in range(200):
        p.step(om0, *no_dist())
    np.testing.assert_allclose(p.state, x0, atol=1e-9)


def test_open_loop_matches_the_builtin_plant_with_disturbances():
    """Asymmetric rotor command, motor lag, a world push at an offset point, a body force and a torque."""
    x0, om0 = hover_state(SEED, (0.0, 0.0, -1.0))
    mj, rb = MujocoPlant(SEED), RigidBodyPlant(SEED)
    S = 10
    P_B = np.array([[0.1, -0.2, 0.05], [0.0, 0.1, 0.0]])
    FW = np.zeros((S, 2, 3))
    FB = np.zeros((S, 2, 3))
    FW[:, 0] = [1.0, -0.5, 0.4]
    FB[:, 1] = [0.0, 0.3, -0.2]
    MB = np.tile([0.01, -0.02, 0.005], (S, 1))
    for p in (mj, rb):
        p.reset(x0, om0)
    cmd = om0 * np.array([1.03, 0.98, 1.0, 1.01])
    for _ in range(50):
        for p in (mj, rb):
            p.step(cmd, FW, FB, P_B, MB)
    # the vehicle tumbles at up to 5 rad/s: MuJoCo holds the applied wrench over each 1 ms step (at
    # the mid-step attitude), the built-in RK4 re-evaluates it per stage; both are second order
    assert np.abs(mj.state - rb.state).max() < 5e-4
    tm = mj.observe(FW[0], FB[0], P_B, MB[0], np.array([True, False]), np.zeros(3))
    tb = rb.observe(FW[0], FB[0], P_B, MB[0], np.array([True, False]), np.zeros(3))
    for a, b in zip(tm[:7], tb[:7], strict=True):
        np.testing.assert_allclose(a, b, atol=2e-3)
    # same states in, same truth out (the accelerometer and the wrench conversion)
    rb.reset(mj.state, mj.omega)
    tb = rb.observe(FW[0], FB[0], P_B, MB[0], np.array([True, False]), np.zeros(3))
    for a, b in zip(tm[:7], tb[:7], strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_plants_agree_on_the_helix():
    """10 s of the seed helix with the experiments' controller: ≤ 1 cm (measured: ~1e-6 m with RK4)."""
    sc = load_scenario(find_scenario("exp4_helix_wind"))
    cfg = sc.build_config(duration=10.0, sensors=PERFECT)
    rb = simulate(SEED, Helix(), [], cfg, noise_covariance=np.eye(6))
    out = {}
    for integ in ("RK4", "Euler"):
        rm = simulate(SEED, Helix(), [], cfg, plant=MujocoPlant(SEED, integrator=integ),
                      noise_covariance=np.eye(6))
        out[integ] = np.linalg.norm(vec(rb.log, "true_p_W") - vec(rm.log, "true_p_W"), axis=1).max()
    print(f"\nhelix 10 s, max position difference builtin vs MuJoCo: RK4 {out['RK4']:.2e} m, "
          f"Euler {out['Euler']:.2e} m")
    assert out["RK4"] <= 1e-4
    assert out["Euler"] <= 0.01
    assert rm.info["plant"] == "mujoco"


def test_plants_agree_with_the_aerodynamics_in_wind():
    """The issue-3 aerodynamics (AeroParams) applied by the MuJoCo plant as an external force: the
    helix in a 3 m/s wind agrees with the built-in aerodynamic plant (measured 4.5e-5 m over 10 s)."""
    from aerowrench.aero.params import aero_preset
    from aerowrench.aero.wind import ConstantWind

    sc = load_scenario(find_scenario("exp4_helix_wind"))
    cfg = sc.build_config(duration=10.0, sensors=PERFECT)
    wind = ConstantWind(3.0, 0.5)
    rb = simulate(SEED, Helix(), [], cfg, wind=wind, aero=aero_preset("seed"), noise_covariance=np.eye(6))
    rm = simulate(SEED, Helix(), [], cfg, wind=wind, plant=MujocoPlant(SEED, aero=aero_preset("seed")),
                  noise_covariance=np.eye(6))
    assert np.abs(vec(rb.log, "true_p_W") - vec(rm.log, "true_p_W")).max() < 1e-3
    f = vec(rb.log, "true_f_aero_W")
    assert np.abs(f).max() > 0.3
    np.testing.assert_allclose(vec(rm.log, "true_f_aero_W"), f, atol=2e-3)


# --------------------------------------------------------------------------- truth in contact


def test_contact_truth_is_consistent():
    """In contact: m·a_B - f_rotor = Rᵀ f_ext (the accelerometer sees exactly the reported wrench),
    the contact wrench equals MuJoCo's constraint force on the vehicle's free joint, and the
    contact point lies on the hull (within the contact's penetration)."""
    world = World(walls=(Wall((0.3, 0.0, -1.0), (-1.0, 0.0, 0.0)),))
    p = MujocoPlant(SEED, world=world)
    x0, om0 = hover_state(SEED, (0.0, 0.0, -1.0))
    x0[3] = 0.3  # flying into the wall, pushed towards it by 1 N at the CoM (not a contact disturbance)
    p.reset(x0, om0)
    FW = np.tile([1.0, 0.0, 0.0], (10, 1, 1))
    P0 = np.zeros((1, 3))
    seen = 0
    for _ in range(100):
        tr = p.observe(FW[0], 0 * FW[0], P0, np.zeros(3), np.zeros(1, bool), np.zeros(3))
        R = quat_to_rotmat(tr.x[6:10])
        f_rot = np.array([0.0, 0.0, -SEED.k_f * np.sum(tr.omega**2)])
        # (to the constraint solver's tolerance: MuJoCo's qacc and contact forces agree to ~1e-8)
        np.testing.assert_allclose(SEED.mass * tr.acc_B - f_rot, R.T @ tr.f_ext_W, atol=1e-6)
        if tr.contact_point_B is not None:
            seen += 1
            qc = p.data.qfrc_constraint[0:6]
            np.testing.assert_allclose(tr.f_contact_W, mj_to_ned(qc[0:3]), atol=1e-9)
            np.testing.assert_allclose(tr.m_contact_B, mj_to_ned(qc[3:6]), atol=1e-9)
            assert abs(p.hull.distance_outside(tr.contact_point_B)) < 5e-3
            assert tr.f_contact_W[0] < 0  # the wall pushes back (south)
            np.testing.assert_allclose(tr.f_ext_W, tr.f_contact_W + [1.0, 0.0, 0.0], atol=1e-12)
        p.step(om0, FW, 0 * FW, P0, np.zeros((10, 3)))
    assert seen > 30


def test_cable_truth_is_the_tendon_force():
    world = World(cable=Cable(length=0.5, payload_mass=0.2, attach_B=(0.05, 0.0, 0.03), initial_angle=0.3))
    p = MujocoPlant(SEED, world=world)
    x0, om0 = hover_state(SEED, (0.0, 0.0, -1.0))
    p.reset(x0, om0)
    for k in range(30):
        tr = p.observe(Z0, Z0, Z0, np.zeros(3), np.zeros(0, bool), np.zeros(3))
        qc = p.data.qfrc_constraint[0:6]
        np.testing.assert_allclose(tr.f_ext_W, mj_to_ned(qc[0:3]), atol=1e-9)
        np.testing.assert_allclose(tr.m_ext_B, mj_to_ned(qc[3:6]), atol=1e-9)
        np.testing.assert_array_equal(tr.f_contact_W, 0.0)
        assert tr.contact_point_B is None
        # the cable pulls towards the payload, about its weight
        d = p.payload_position_W() - (tr.x[0:3] + quat_to_rotmat(tr.x[6:10]) @ [0.05, 0.0, 0.03])
        assert np.cross(d, tr.f_ext_W) == pytest.approx(np.zeros(3), abs=1e-9)
        if k >= 3:  # released taut at exactly the cable's length: the tension builds in the first steps
            assert d @ tr.f_ext_W > 0
        p.step(om0, *no_dist())
    assert 0.5 * 0.2 * 9.81 < p.cable_tension() < 2 * 0.2 * 9.81


def test_moving_rod_and_world_validation():
    r = Rod((0.0, 1.0), ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
    np.testing.assert_allclose(r.position_W([-1.0, 0.5, 2.0]), [[0, 0, 0], [0.5, 0, 0], [1, 0, 0]])
    from aerowrench.errors import ParameterError

    with pytest.raises(ParameterError, match="Pole.end_W"):
        Pole((0, 0, 0), (0, 0, 0))
    with pytest.raises(ParameterError, match="Rod.times"):
        Rod((1.0, 0.5), ((0, 0, 0), (1, 0, 0)))
    with pytest.raises(ParameterError, match="wind"):
        MujocoPlant(SEED).observe(Z0, Z0, Z0, np.zeros(3), np.zeros(0, bool), np.zeros(3), wind_W=np.zeros(3))


def test_aero_hook_is_applied_and_reported():
    """A callable (x, omega, wind) -> (f_B, m_B) is an external force: a pure drag decelerates."""
    calls = []

    def drag(x, omega, wind_W):
        calls.append(wind_W)
        R = quat_to_rotmat(x[6:10])
        return R.T @ (-0.5 * (x[3:6] - wind_W)), np.array([0.0, 0.0, 0.001])

    p = MujocoPlant(SEED, aero=drag)
    x0, om0 = hover_state(SEED, (0.0, 0.0, -1.0))
    x0[3] = 1.0
    p.reset(x0, om0)
    tr = p.observe(Z0, Z0, Z0, np.zeros(3), np.zeros(0, bool), np.zeros(3),
                   wind_W=np.array([0.0, 0.2, 0.0]))
    np.testing.assert_allclose(tr.f_aero_W, [-0.5, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(tr.f_ext_W, tr.f_aero_W, atol=1e-12)
    np.testing.assert_allclose(tr.m_aero_B, [0, 0, 0.001])
    np.testing.assert_allclose(SEED.mass * tr.acc_B[0], -0.5, atol=1e-9)
    p.step(om0, *no_dist(), wind_W=np.zeros((10, 3)))
    assert len(calls) == 11 and p.state[3] < 1.0


# --------------------------------------------------------------------------- scenarios


@pytest.fixture(scope="module")
def runs():
    names = ("mujoco_wall_contact", "mujoco_pole_touch", "mujoco_rod_push", "mujoco_cable_payload")
    return {n: run_scenario(n) for n in names}


def contact_force_error(o):
    """RMSE and mean magnitude (N) of the contact force estimate in contact, outside 3/K after onsets."""
    log, cfg = o.result.log, o.scenario.build_config()
    t = log["t"].to_numpy()
    on = log["true_contact"].to_numpy()
    settle = 3.0 / min(cfg.estimator_gains.k_f)
    ok = on.copy()
    for a in edges(on)[0]:
        ok &= ~((t >= t[a]) & (t < t[a] + settle))
    fc, fe = vec(log, "true_f_contact_W"), vec(log, "est_f_ext_W")
    e = np.linalg.norm(fe - fc, axis=1)[ok]
    return float(np.sqrt(np.mean(e**2))), float(np.mean(np.linalg.norm(fc[ok], axis=1)))


def max_tilt(log):
    q = vec(log, "true_q_WB", "wxyz")
    return float(np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1))).max())


@pytest.mark.parametrize("name", ["mujoco_wall_contact", "mujoco_pole_touch", "mujoco_rod_push"])
def test_contact_force_estimated_within_10_percent(runs, name):
    o = runs[name]
    rmse, mean = contact_force_error(o)
    print(f"\n{name}: contact force RMSE {rmse:.3f} N, mean {mean:.3f} N ({100 * rmse / mean:.1f} %)")
    assert mean > 0.3
    assert rmse <= 0.1 * mean


@pytest.mark.parametrize("name", ["mujoco_wall_contact", "mujoco_pole_touch", "mujoco_rod_push"])
def test_contact_detected_in_time_and_not_while_free(runs, name):
    o = runs[name]
    m, log = o.result.metrics, o.result.log
    lat = m["chi2_detection_latencies_s"]
    assert lat and max(lat) <= 0.1, lat
    t = log["t"].to_numpy()
    on = log["true_contact"].to_numpy()
    flag = log["det_chi2_flag"].to_numpy()
    k = 5.0 / min(o.scenario.build_config().estimator_gains.k_f)
    free = ~on
    for b in edges(on)[1]:  # the estimate decays for a few 1/K after a release
        free &= ~((t >= t[min(b, len(t) - 1)]) & (t < t[min(b, len(t) - 1)] + k))
    assert free.sum() > 300
    assert not np.any(flag & free)
    assert o.checks["all_passed"]


@pytest.mark.parametrize("name", ["mujoco_wall_contact", "mujoco_pole_touch", "mujoco_rod_push"])
def test_no_crash(runs, name):
    log = runs[name].result.log
    assert max_tilt(log) < 30.0
    p = vec(log, "true_p_W")
    assert np.all(np.isfinite(p)) and np.all(p[:, 2] < -0.5)  # never lost height
    np.testing.assert_allclose(p[-1], vec(log, "ref_p_W")[-1], atol=0.05)  # back where asked at the end


@pytest.mark.parametrize("name", ["mujoco_wall_contact", "mujoco_pole_touch", "mujoco_rod_push"])
def test_contact_localised_within_3cm_in_half_a_second(runs, name):
    m = runs[name].result.metrics
    print(f"\n{name}: localisation median {1e3 * m['contact_location_median_err_m']:.1f} mm, "
          f"p90 {1e3 * m['contact_location_p90_err_m']:.1f} mm, "
          f"convergence {m['contact_location_convergence_per_contact_s']} s")
    assert m["contact_location_median_err_m"] <= 0.03
    assert m["contact_location_convergence_s"] <= 0.5


def test_cable_payload_wrench_followed(runs):
    o = runs["mujoco_cable_payload"]
    log = o.result.log
    t = log["t"].to_numpy()
    ok = t >= 3.0 / min(o.scenario.build_config().estimator_gains.k_f)
    out = {}
    for kind, est, tru in (("force", "est_f_ext_W", "true_f_ext_W"),
                           ("torque", "est_m_ext_B", "true_m_ext_B")):
        e = np.linalg.norm(vec(log, est) - vec(log, tru), axis=1)[ok]
        out[kind] = (float(np.sqrt(np.mean(e**2))), float(np.mean(np.linalg.norm(vec(log, tru)[ok], axis=1))))
    print(f"\ncable payload: force RMSE {out['force'][0]:.3f} N of mean {out['force'][1]:.3f} N; torque RMSE "
          f"{out['torque'][0]:.4f} N·m of mean {out['torque'][1]:.4f} N·m")
    f_W = vec(log, "true_f_ext_W")
    assert np.ptp(f_W[ok, 0]) > 0.3  # it really swings (horizontal cable force changes sign)
    assert not log["true_contact"].any()
    for kind in out:
        assert out[kind][0] <= 0.1 * out[kind][1]


# --------------------------------------------------------------------------- CLI


def test_cli_plant_flag(tmp_path, capsys):
    src = find_scenario("mujoco_pole_touch").read_text()
    short = tmp_path / "pole_short.toml"
    short.write_text(src.replace('name = "mujoco_pole_touch"', 'name = "pole_short"')
                     .replace("duration = 16.0", "duration = 6.0"))
    assert main(["run", str(short), "--plant", "builtin", "--out", str(tmp_path / "b")]) == 2
    assert "need the MuJoCo plant" in capsys.readouterr().err
    out = tmp_path / "m"
    assert main(["run", str(short), "--out", str(out), "--format", "csv"]) == 0
    for f in ("log.csv", "metrics.json", "contact_location.png", "wrench.png"):
        assert (out / f).exists(), f
    import json

    m = json.loads((out / "metrics.json").read_text())
    assert m["plant"] == "mujoco" and m["contact_location_median_err_m"] < 0.03
    # a scenario without a world runs on either plant
    src = find_scenario("exp6_impulse_hover").read_text()
    imp = tmp_path / "imp.toml"
    imp.write_text(src.replace("duration = ", "duration = 3.0 #"))
    assert main(["run", str(imp), "--plant", "mujoco", "--no-figures", "--out", str(tmp_path / "i")]) == 0
    with pytest.raises(ScenarioError):
        load_scenario(short).plant_kind("builtin")


def test_mujoco_plant_runs_builtin_disturbances_like_the_builtin_plant():
    """A scenario's disturbances (here a contact push and a torque) act the same on both plants."""
    push = PointForce((1.5, -0.5, 0.3), (0.1, 0.2, 0.0), Box(0.5, 1.5), "W", "contact")
    tq = Torque((0.0, 0.02, 0.0), Box(0.2, 1.0), "wind")
    sc = load_scenario(find_scenario("exp4_helix_wind"))
    cfg = sc.build_config(duration=2.0, sensors=PERFECT)
    a = simulate(SEED, Helix(), [push, tq], cfg, noise_covariance=np.eye(6))
    b = simulate(SEED, Helix(), [push, tq], cfg, plant=MujocoPlant(SEED), noise_covariance=np.eye(6))
    assert np.abs(vec(a.log, "true_p_W") - vec(b.log, "true_p_W")).max() < 1e-5
    for base in ("true_f_ext_W", "true_m_ext_B", "true_f_contact_W", "true_m_contact_B"):
        np.testing.assert_allclose(vec(a.log, base), vec(b.log, base), atol=1e-5)
    np.testing.assert_array_equal(a.log["true_contact"], b.log["true_contact"])
    assert math.isclose(a.metrics["force_rmse_N"], b.metrics["force_rmse_N"], rel_tol=1e-3)
