"""Run metrics (SPEC §8), computed from a log; every figure states its units in its name.

Settling window: wrench errors are taken over samples at least
``settle_s = 3/min(K)`` after every start or end of a disturbance (the
estimator's own lag is excluded; its rise time is reported separately).
Detection: without an aerodynamic model the detectors flag any external wrench; latency is
measured from each contact onset (``true_contact`` rising edge), false alarms
are flags raised while no external wrench acts at all (``true_disturbed``
false) outside ``5/min(K)`` after a disturbance ends (the estimate still
decays then), counted as events (rising edges) per minute of that
quiet flight.
Recovery: the last time the position error exceeds 5 cm.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

__all__ = ["compute_metrics", "edges", "recovery_time", "quiet_mask", "flag_figures",
           "CONTACT_TOL_S", "LATCH_S"]

TOL_RECOVERY_M = 0.05
#: a contact not flagged within this time of its onset counts as missed (latency inf)
LATENCY_WINDOW_S = 5.0
#: a flag raised within this time (s) before a contact's onset or after its end is the contact's
#: (:func:`flag_figures`); outside it a flag is a false alarm
CONTACT_TOL_S = 0.5
#: a run is latched when its flag stays up this long (s) at a stretch with no contact near
LATCH_S = 2.0


class _Columns:
    """A log's columns as 1-D arrays, each looked up once: a DataFrame or a mapping column -> array."""

    def __init__(self, log):
        self._log = log
        self._got: dict[str, np.ndarray] = {}
        self.names = list(log.columns) if isinstance(log, pd.DataFrame) else list(log)

    def __getitem__(self, name: str) -> np.ndarray:
        a = self._got.get(name)
        if a is None:
            a = self._log[name]
            a = self._got[name] = a.to_numpy() if isinstance(a, pd.Series) else np.asarray(a)
        return a


def _vec(log, base: str) -> np.ndarray:
    """(N, 3) array of the columns ``base_x``, ``base_y``, ``base_z``."""
    x, y, z = (log[f"{base}_{c}"] for c in "xyz")
    out = np.empty((len(x), 3), dtype=np.result_type(x, y, z))
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    return out


#: the smallest estimator gain of an observer configuration (frozen), by the configuration
_MIN_GAIN: dict = {}


def _min_gain(cfg) -> float:
    """``min(k_f, k_m)`` of a run's estimator gains (1/s), once per observer configuration."""
    ocfg = getattr(cfg, "observer", None)
    hit = _MIN_GAIN.get(id(ocfg)) if ocfg is not None else None
    if hit is not None and hit[0] is ocfg:
        return hit[1]
    gains = cfg.estimator_gains
    K = min(min(gains.k_f), min(gains.k_m))
    if ocfg is not None:
        if len(_MIN_GAIN) >= 64:
            _MIN_GAIN.clear()
        _MIN_GAIN[id(ocfg)] = (ocfg, K)
    return K


def edges(flag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of rising and falling edges of a boolean series."""
    f = np.asarray(flag, dtype=bool)
    padded = np.zeros(f.size + 2, dtype=bool)
    padded[1:-1] = f
    # padded with False at both ends, the changes alternate: rising, falling, rising, ...
    change = np.flatnonzero(padded[1:] != padded[:-1])
    return change[0::2], change[1::2]


def quiet_mask(t: np.ndarray, positive: np.ndarray, K: float, start: float = -math.inf) -> np.ndarray:
    """Samples where a detector flag counts as a false alarm.

    Not ``positive``, not within ``5/K`` after a ``positive`` stretch ends (the estimate still
    decays: that is the release latency, not a false alarm) and not before ``start`` (s).
    """
    quiet = ~np.asarray(positive, dtype=bool) & (t >= start)
    _, f = edges(positive)
    for k in f:
        te = t[min(k, len(t) - 1)]
        quiet &= ~((t >= te) & (t < te + 5.0 / K))
    return quiet


def _near_positive(t: np.ndarray, pos: np.ndarray, tol_s: float):
    """(samples within ``tol_s`` of a ``pos`` stretch, its rising and falling edges, dt) of
    :func:`flag_figures`."""
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else 0.0
    pr, pf = edges(pos)
    near = np.zeros(n, dtype=bool)
    for a, b in zip(pr, pf, strict=True):
        t_on, t_off = t[a], t[b - 1] + dt
        near |= (t >= t_on - tol_s) & (t < t_off + tol_s)
    return near, pr, pf, dt


def flag_figures(t: np.ndarray, flag: np.ndarray, positive: np.ndarray, tol_s: float = CONTACT_TOL_S,
                 latch_s: float = LATCH_S, *, _near=None) -> dict:
    """What a user suffers from a detector flag: false stretches, release times, latching.

    Every sample counts, from the first (start-up included) and during contacts: a flag-up
    stretch is *false* when no sample of it lies within ``tol_s`` of a ``positive`` stretch
    (``[onset - tol_s, end + tol_s)``). A contact's *release time* is the time from its end (the
    first sample without it) until the flag is down, for contacts the flag saw (up at any sample
    of the contact; 0 when already down at the end, inf when it never drops before the log ends
    or the next contact starts; contacts lasting to the end of the log are left out). A run is
    *latched* when the flag stays up longer than ``latch_s`` at a stretch with no contact within
    ``tol_s``: a phantom contact, or a real one the flag does not let go of.

    Parameters
    ----------
    t : (N,) s, uniformly sampled
    flag, positive : (N,) bool
        The detector's flag; the truth it should flag (``true_contact`` with discrimination).
    tol_s, latch_s : float, s

    Returns
    -------
    dict
        ``false_stretches`` (int), ``exposure_s`` (float: time farther than ``tol_s`` from every
        contact, the denominator of a rate), ``false_flag_s`` (flag-up time there), ``release_s``
        (list of float), ``longest_false_s`` (longest flag-up stretch there, s), ``latched`` (bool),
        ``latched_at_end`` (bool: latched and still up at the last sample).
    """
    t = np.asarray(t, dtype=float)
    flag = np.asarray(flag, dtype=bool)
    n = len(t)
    # ``_near``: :func:`_near_positive` of (t, positive, tol_s), made once for a log's detectors
    if _near is None:
        _near = _near_positive(t, np.asarray(positive, dtype=bool), tol_s)
    near, pr, pf, dt = _near
    fr, ff = edges(flag)
    false = sum(1 for a, b in zip(fr, ff, strict=True) if not near[a:b].any())
    far_up = flag & ~near
    ur, uf = edges(far_up)
    longest = float(max((b - a for a, b in zip(ur, uf, strict=True)), default=0) * dt)
    latched = longest > latch_s
    release = []
    for i, (a, b) in enumerate(zip(pr, pf, strict=True)):
        if b >= n or not flag[a:b].any():
            continue
        stop = pr[i + 1] if i + 1 < len(pr) else n
        down = np.flatnonzero(~flag[b:stop])
        release.append(float(down[0] * dt) if down.size else math.inf)
    at_end = bool(latched and far_up[-1] and uf.size and (uf[-1] - ur[-1]) * dt > latch_s)
    return {"false_stretches": int(false), "exposure_s": float((~near).sum() * dt),
            "false_flag_s": float(far_up.sum() * dt), "release_s": release, "longest_false_s": longest,
            "latched": bool(latched), "latched_at_end": at_end}


def recovery_time(t: np.ndarray, err: np.ndarray, tol: float = TOL_RECOVERY_M) -> float:
    """Time (s) after which ``err`` stays below ``tol``; ``t[0]`` if always below, inf if never."""
    above = np.flatnonzero(err > tol)
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return math.inf
    return float(t[above[-1] + 1])


def _rmse(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e * e, axis=-1)))) if e.size else math.nan


def _maxerr(e: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(e, axis=-1))) if e.size else math.nan


def _rise_time(t, est, true, onset, frac=0.6321205588285577):
    """First time after ``onset`` the estimate's projection on the truth reaches ``frac`` of it."""
    k0 = int(np.searchsorted(t, onset))
    # candidates found on whole arrays with a margin, each then tested sample by sample as defined
    # (the same figure as a scan of every sample: a sample that passes is always a candidate)
    e, tr = est[k0:], true[k0:]
    nn = np.sqrt(np.sum(tr * tr, axis=1))
    proj = np.sum(e * tr, axis=1)
    slack = 1e-9 * (np.abs(e) * np.abs(tr)).sum(axis=1) + 1e-12
    cand = np.flatnonzero((nn > 1e-9 * (1 - 1e-6)) & (proj >= frac * nn * nn - slack - 1e-9 * nn * nn))
    for k in cand + k0:
        n = np.linalg.norm(true[k])
        if n > 1e-9 and est[k] @ true[k] / n >= frac * n:
            return float(t[k] - onset)
    return math.nan


def _wind_metrics(log, t, contact, settle) -> dict:
    """Wind estimate and discrimination figures (runs with a wind estimator)."""
    w_t, w_e = _vec(log, "true_wind_W"), _vec(log, "est_wind_W")
    e = w_e - w_t
    sp_t = np.linalg.norm(w_t[:, :2], axis=1)
    late = t >= t[0] + settle
    out = {"wind_rmse_m_s": _rmse(e[late]),
           "wind_speed_rmse_m_s": float(np.sqrt(np.mean((np.linalg.norm(w_e, axis=1)
                                                         - np.linalg.norm(w_t, axis=1))[late] ** 2)))}
    ang = np.degrees(np.abs(np.angle(np.exp(1j * (np.arctan2(w_e[:, 1], w_e[:, 0])
                                                   - np.arctan2(w_t[:, 1], w_t[:, 0]))))))
    sel = late & (sp_t > 2.0)
    out["wind_direction_err_deg"] = float(np.sqrt(np.mean(ang[sel] ** 2))) if sel.any() else math.nan
    fc_t, fc_e = _vec(log, "true_f_contact_W"), _vec(log, "est_f_contact_W")
    ok = contact.copy()
    r, _ = edges(contact)
    for k in r:
        ok &= ~((t >= t[k]) & (t < t[k] + settle))
    out["contact_force_rmse_N"] = _rmse((fc_e - fc_t)[ok]) if ok.any() else math.nan
    out["contact_force_rmse_all_N"] = _rmse((fc_e - fc_t)[contact]) if contact.any() else math.nan
    if contact.any():
        k0 = int(r[0])
        base = w_e[max(k0 - 1, 0)]
        out["wind_shift_during_contact_m_s"] = float(np.max(np.linalg.norm(w_e[contact] - base, axis=1)))
    else:
        out["wind_shift_during_contact_m_s"] = math.nan
    return out


def compute_metrics(log, cfg, info: dict) -> dict:
    """Metrics of one run (flat dict, JSON-ready; NaN where not applicable).

    ``log``: the run's log, a DataFrame or a mapping column name -> (N,) array (the same columns;
    :mod:`aerowrench.sim.compiled` gives its arrays before they become the DataFrame).
    """
    log = _Columns(log)
    t = log["t"]
    dt = float(t[1] - t[0]) if len(t) > 1 else cfg.dt_control
    f_t, f_e = _vec(log, "true_f_ext_W"), _vec(log, "est_f_ext_W")
    m_t, m_e = _vec(log, "true_m_ext_B"), _vec(log, "est_m_ext_B")
    K = _min_gain(cfg)
    settle = 3.0 / K
    dist = log["true_disturbed"]
    ok = np.ones(len(t), dtype=bool)
    r, f = edges(dist)
    marks = np.concatenate([r, f])
    for k in marks:
        ok &= ~((t >= t[min(k, len(t) - 1)]) & (t < t[min(k, len(t) - 1)] + settle))
    m = {
        "duration_s": float(t[-1] + dt),
        "estimator": info.get("estimator"),
        "vehicle": info.get("vehicle"),
        "plant": info.get("plant"),
        "settle_window_s": settle,
        "force_rmse_N": _rmse((f_e - f_t)[ok]),
        "force_max_err_N": _maxerr((f_e - f_t)[ok]),
        "torque_rmse_Nm": _rmse((m_e - m_t)[ok]),
        "torque_max_err_Nm": _maxerr((m_e - m_t)[ok]),
        "force_rmse_all_N": _rmse(f_e - f_t),
        "torque_rmse_all_Nm": _rmse(m_e - m_t),
    }
    if r.size:
        t0 = t[r[0]]
        m["force_rise_time_63_s"] = _rise_time(t, f_e, f_t, t0)
        m["torque_rise_time_63_s"] = _rise_time(t, m_e, m_t, t0)
    else:
        m["force_rise_time_63_s"] = math.nan
        m["torque_rise_time_63_s"] = math.nan

    p_t = _vec(log, "true_p_W")
    p_r = _vec(log, "ref_p_W")
    err = np.linalg.norm(p_t - p_r, axis=-1)
    m["position_rmse_m"] = float(np.sqrt(np.mean(err**2)))
    m["position_max_err_m"] = float(np.max(err))
    m["position_final_err_m"] = float(err[-1])
    m["recovery_time_s"] = recovery_time(t, err)
    if f.size:
        t_end = float(t[f[-1] - 1] + dt) if f[-1] < len(t) else float(t[-1] + dt)
    else:
        t_end = math.nan
    m["disturbance_end_s"] = t_end

    contact = log["true_contact"]
    cr, cf = edges(contact)
    if info.get("discrimination"):
        # with an aerodynamic model the detectors look for contact, not for any wrench
        dist, r, f = contact, cr, cf
        m.update(_wind_metrics(log, t, contact, settle))
    quiet = quiet_mask(t, dist, K)
    undist_min = quiet.sum() * dt / 60.0
    near = _near_positive(t, np.asarray(dist, dtype=bool), CONTACT_TOL_S)
    before_onset = t < (t[r[0]] if r.size else math.inf)
    for name in sorted({c[4:-5] for c in log.names if c.startswith("det_") and c.endswith("_flag")}):
        flag = log[f"det_{name}_flag"]
        lat = []
        for k in cr:
            hit = np.flatnonzero(flag[k:k + int(round(LATENCY_WINDOW_S / dt)) + 1])
            lat.append(float(hit[0] * dt) if hit.size else math.inf)
        fr, _ = edges(flag & quiet)
        m[f"{name}_detection_latency_s"] = max(lat) if lat else math.nan
        m[f"{name}_detection_latencies_s"] = lat
        m[f"{name}_true_positive_samples"] = int(np.sum(flag & dist))
        m[f"{name}_false_positive_samples"] = int(np.sum(flag & quiet))
        m[f"{name}_false_alarm_events"] = int(fr.size)
        m[f"{name}_false_alarms_per_min"] = float(fr.size / undist_min) if undist_min > 0 else math.nan
        m[f"{name}_detected_before_onset"] = bool(np.any(flag[before_onset]))
        m[f"{name}_recall"] = float(np.mean(flag[dist])) if dist.any() else math.nan
        ff = flag_figures(t, flag, dist, _near=near)
        m[f"{name}_false_stretches"] = ff["false_stretches"]
        m[f"{name}_false_stretches_per_hour"] = (ff["false_stretches"] / (ff["exposure_s"] / 3600.0)
                                                 if ff["exposure_s"] > 0 else math.nan)
        m[f"{name}_false_flag_s"] = ff["false_flag_s"]
        m[f"{name}_release_times_s"] = ff["release_s"]
        m[f"{name}_latched"] = ff["latched"]
    m["wall_time_s"] = float(info.get("wall_time_s", math.nan))
    m["wall_s_per_sim_s"] = m["wall_time_s"] / m["duration_s"]
    m["realtime_factor"] = m["duration_s"] / m["wall_time_s"] if m["wall_time_s"] > 0 else math.nan
    return m
