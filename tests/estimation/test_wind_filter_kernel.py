"""The wind filter's compiled step (aerowrench.kernels.wind_ekf_step) against its numpy transcription.

The kernel solves the model's inflow at the seven airspeeds of a step side by side and writes its
small linear algebra out by hand; the transcription below is the textbook EKF step with numpy's
solvers, on the same model (est_model, itself checked against its numpy transcription in
test_wind_estimation.py).
"""

import math

import numpy as np
import pytest

from aerowrench import kernels
from aerowrench.aero.model import INFLOW_NEWTON, EstimatorAeroModel
from aerowrench.estimation.wind import WindEstimatorParams, resolve_params
from aerowrench.experiments.scenarios import models_dir
from aerowrench.rotations import quat_to_rotmat

MODEL = EstimatorAeroModel.load(models_dir() / "seed.aero.npz")
RPOS = np.ascontiguousarray(MODEL.rotor_positions, float)


def _model(w, v, d_xy, cd_area, eta):
    f, m, P = np.empty(3), np.empty(3), np.empty(len(w))
    mo = MODEL
    kernels.est_model(np.asarray(w, float), np.asarray(v, float), mo.k_f, mo.rho, mo.rotor_area, RPOS, d_xy,
                      mo.d_z, cd_area, mo.k_inflow, eta, mo.p_idle, INFLOW_NEWTON, f, m, P, None)
    return f, m, P


def numpy_ekf_step(x, P, q, dt, R, v_W, w, Pm, use_p, fm, fk, use_f, sig_p, sig_f, rel_f, gate, kf_veh, qg,
                   bound, adapt, t_vz, sig_vz, v_drag, v_learn):
    """One predict + update of the wind EKF (kernels.wind_ekf_step's documentation), in numpy."""
    x, P = x.copy(), P.copy()
    mo = MODEL
    n, p = len(w), len(x) - 3
    nx = 3 + p
    if p > 3:  # the vertical wind's running mean
        a = -math.expm1(-dt / t_vz)
        A = np.eye(nx)
        A[6, 6], A[6, 2] = 1.0 - a, a
        x = A @ x
        P = A @ P @ A.T
    P[:3, :3] += np.eye(3) * q * dt
    for j in range(min(p, 3)):
        P[3 + j, 3 + j] += qg[j] * dt
    gT, gP, sD = np.exp(x[3:6]) if p else (1.0, 1.0, 1.0)
    Tn = kf_veh * np.sum(w * w)
    vr = R.T @ (v_W - x[:3])
    dxy, cda, et = mo.d_xy * sD, mo.cd_area * sD, mo.eta / gP
    f0, _, P0 = _model(w, vr, dxy, cda, et)
    h = 0.05
    Jv = np.empty((3 + n, 3))
    for j in range(3):
        vv = vr.copy()
        vv[j] += h
        fp, _, Pp = _model(w, vv, dxy, cda, et)
        vv[j] -= 2 * h
        fn, _, Pn = _model(w, vv, dxy, cda, et)
        Jv[:, j] = np.concatenate([fp - fn, Pp - Pn]) / (2 * h)
    H = np.zeros((3 + n, nx))
    H[:, :3] = -Jv @ R.T
    H[:3, :3] *= gT
    if p:
        H[:3, 3] = gT * f0
        H[2, 3] -= gT * Tn
        H[3:, 4] = P0 - mo.p_idle
        if vr @ vr >= v_drag**2:
            H[:3, 5] = gT * (f0 - _model(w, vr, 0.0, 0.0, et)[0])
    y = np.concatenate([fm - fk - gT * f0, Pm - P0])
    y[2] += (gT - 1.0) * Tn
    Rn = np.concatenate([sig_f**2 + (rel_f * np.abs(f0)) ** 2 + 1e-6, sig_p**2])
    S = H @ P @ H.T + np.diag(Rn)
    nis_f = y[:3] @ np.linalg.solve(S[:3, :3], y[:3])
    # against the wind alone (the known contact left in), and the contact test's: the smaller of the two
    nis_a = (y[:3] + fk) @ np.linalg.solve(S[:3, :3], y[:3] + fk) if np.any(fk) else nis_f
    nis_c = min(nis_f, nis_a)
    nis_p = y[3:] @ np.linalg.solve(S[3:, 3:], y[3:]) if use_p else 0.0
    force_in = use_f and nis_f < gate
    learn = p > 0 and adapt and force_in and vr @ vr <= v_learn**2
    rows = ([0, 1, 2] if force_in else []) + (list(range(3, 3 + n)) if use_p else [])
    Hs, ys, Rs = H[rows], y[rows], Rn[rows]
    if learn and p > 3 and dt > 0:
        e6 = np.zeros((1, nx))
        e6[0, 6] = 1.0
        Hs, ys, Rs = np.vstack([Hs, e6]), np.append(ys, -x[6]), np.append(Rs, sig_vz**2 * t_vz / dt)
    nis = 0.0
    if len(ys):
        Ss = Hs @ P @ Hs.T + np.diag(Rs)
        K = P @ Hs.T @ np.linalg.inv(Ss)
        if p and not learn:  # Schmidt: the gains held, Joseph form
            K[3:] = 0.0
            IKH = np.eye(nx) - K @ Hs
            x = x + K @ ys
            P = IKH @ P @ IKH.T + K @ np.diag(Rs) @ K.T
        else:
            x = x + K @ ys
            P = (np.eye(nx) - K @ Hs) @ P
        P = 0.5 * (P + P.T)
        nis = ys @ np.linalg.solve(Ss, ys)
    if p:
        x[3:6] = np.clip(x[3:6], -bound, bound)
        gT, gP, sD = np.exp(x[3:6])
        dxy, cda, et = mo.d_xy * sD, mo.cd_area * sD, mo.eta / gP
    f, m, _ = _model(w, R.T @ (v_W - x[:3]), dxy, cda, et)
    corr = R @ ((gT - 1.0) * (f - np.array([0.0, 0.0, Tn])))
    out = np.concatenate([[nis_a, nis, float(force_in)], R @ f + corr, m, [nis_p], corr, [nis_c]])
    return x, P, out


@pytest.mark.parametrize("adapt", [False, True])
def test_wind_ekf_step_matches_numpy_transcription(adapt):
    pa = resolve_params(WindEstimatorParams(adapt=adapt), MODEL)
    rng = np.random.default_rng(3)
    n = MODEL.n_rotors
    qg = np.array([pa.adapt_q, pa.adapt_q, pa.adapt_q_drag])
    bound = np.array([pa.adapt_bound, pa.adapt_bound, pa.adapt_bound_drag])
    sig_f = np.array([0.03, 0.03, 0.05])
    worst = 0.0
    for trial in range(120):
        nx = 7 if adapt else 3
        x = rng.normal(0.0, 3.0, nx)
        if adapt:
            x[3:6] = rng.normal(0.0, 0.1, 3)
            x[6] = rng.normal(0.0, 0.5)
        L = rng.normal(0.0, 0.3, (nx, nx))
        P = L @ L.T + 0.05 * np.eye(nx)
        qv = rng.normal(size=4)
        qv[1:] *= 0.3
        R = quat_to_rotmat(qv / np.linalg.norm(qv))
        w = 560.0 * (1.0 + rng.normal(0.0, 0.1, n))
        v_W, fm = rng.normal(0.0, 4.0, 3), rng.normal(0.0, 1.0, 3)
        fk = np.zeros(3) if trial % 4 == 0 else rng.normal(0.0, 1.0, 3)  # a contact taken as known
        Pm, sig_p = rng.uniform(5.0, 60.0, n), rng.uniform(0.2, 2.0, n)
        use_p, use_f, learn = bool(trial & 1), bool(trial & 2) or trial % 3 == 0, bool(trial & 4)
        dt = 0.0 if trial % 7 == 0 else 0.004
        gate = math.inf if trial % 5 == 0 else 12.0
        v_drag = 1.0 if trial % 3 == 0 else math.inf
        args = (pa.q_wind, dt, R, v_W, w, Pm, use_p, fm, fk, use_f, sig_p, sig_f, pa.model_rel_force, gate)
        tail = (MODEL.k_f, qg, bound, learn, pa.adapt_vertical_window, pa.adapt_vertical_sigma, v_drag,
                pa.adapt_max_airspeed)
        xr, Pr, outr = numpy_ekf_step(x, P, *args, *tail)
        xk, Pk, outk = x.copy(), P.copy(), np.zeros(14)
        mo = MODEL
        kernels.wind_ekf_step(xk, Pk, *args, mo.k_f, mo.rho, mo.rotor_area, RPOS, mo.d_xy, mo.d_z, mo.cd_area,
                              mo.k_inflow, mo.eta, mo.p_idle, INFLOW_NEWTON, *tail, outk)
        for got, ref in ((xk, xr), (Pk, Pr), (outk, outr)):
            # each vector / matrix relative to its largest entry (a covariance's small off-diagonal
            # entries are differences of large ones)
            worst = max(worst, float(np.max(np.abs(got - ref)) / np.max(np.abs(ref))))
    print(f"largest relative difference: {worst:.1e}")
    assert worst < 3e-12  # measured: 1.1e-12 (3 states), 1.1e-12 (7)


def test_lockstep_inflow_is_the_model_to_the_last_bit():
    """The filter's side-by-side inflow solve gives est_model's numbers exactly, at every airspeed."""
    rng = np.random.default_rng(4)
    mo = MODEL
    c = 1.0 / (2.0 * mo.rho * mo.rotor_area)
    L = np.empty((6, 7 * mo.n_rotors))
    for _ in range(50):
        w = rng.uniform(0.0, 900.0, mo.n_rotors)
        VV = rng.normal(0.0, 6.0, (7, 3))
        kernels._est_inflow_lockstep(w, VV, 7, mo.k_f, c, mo.k_inflow, INFLOW_NEWTON, L)
        for k in range(7):
            f, m, P = np.empty(3), np.empty(3), np.empty(mo.n_rotors)
            kernels._est_model_solved(w, VV[k], L, k, mo.k_f, mo.rho, RPOS, mo.d_xy, mo.d_z, mo.cd_area,
                                      mo.eta, mo.p_idle, f, m, P)
            fr, mr, Pr = _model(w, VV[k], mo.d_xy, mo.cd_area, mo.eta)
            np.testing.assert_array_equal(np.concatenate([f, m, P]), np.concatenate([fr, mr, Pr]))
