"""Run metrics (SPEC §8), computed from a log; every figure states its units in its name.

Settling window: wrench errors are taken over samples at least
``settle_s = 3/min(K)`` after every start or end of a disturbance (the
estimator's own lag is excluded; its rise time is reported separately). The wind
estimate's errors are taken from ``settle_s`` after the start, and from
``SimConfig.wind_metrics_from`` on where that is later (e.g. the hover after a manoeuvre).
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

import numba as nb
import numpy as np
import pandas as pd

from .._memo import IdentityMemo, Memo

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

    def __init__(self, log, vectors=None):
        self._log = log
        self._got: dict[str, np.ndarray] = {}
        self._vectors = vectors or {}
        self.names = list(log.columns) if isinstance(log, pd.DataFrame) else list(log)

    def vec(self, base: str) -> np.ndarray:
        """:func:`_vec` of ``base``: the (N, 3) array given for it, else made from the columns."""
        v = self._vectors.get(base)
        return _vec(self, base) if v is None else v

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
_MIN_GAIN = IdentityMemo()
#: the detectors of a log (sorted), by its column names
_DETECTORS = Memo()


def _min_gain(cfg) -> float:
    """``min(k_f, k_m)`` of a run's estimator gains (1/s), once per observer configuration."""
    ocfg = getattr(cfg, "observer", None)

    def make() -> float:
        gains = cfg.estimator_gains
        return min(min(gains.k_f), min(gains.k_m))

    return make() if ocfg is None else _MIN_GAIN.get((ocfg,), make)


def _detector_names(columns) -> list[str]:
    """The detectors whose flags a log with these columns has (sorted)."""
    key = tuple(columns)
    return list(_DETECTORS.get(key, lambda: tuple(sorted({c[4:-5] for c in key
                                                          if c.startswith("det_") and c.endswith("_flag")}))))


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
    return _quiet(t, positive, K, start, edges(positive)[1])


def _quiet(t: np.ndarray, positive: np.ndarray, K: float, start: float, f: np.ndarray) -> np.ndarray:
    """:func:`quiet_mask` with the falling edges ``f`` of ``positive`` already found."""
    quiet = ~np.asarray(positive, dtype=bool) & (t >= start)
    for k in f:
        te = t[min(k, len(t) - 1)]
        quiet &= ~((t >= te) & (t < te + 5.0 / K))
    return quiet


def _near_positive(t: np.ndarray, pos: np.ndarray, tol_s: float, pos_edges=None):
    """(samples within ``tol_s`` of a ``pos`` stretch, its rising and falling edges, dt) of
    :func:`flag_figures` (``pos_edges``: :func:`edges` of ``pos``, where already found)."""
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else 0.0
    pr, pf = edges(pos) if pos_edges is None else pos_edges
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
    far_up = flag > near  # up, and not near a positive stretch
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
    return {"false_stretches": int(false), "exposure_s": float((n - np.count_nonzero(near)) * dt),
            "false_flag_s": float(np.count_nonzero(far_up) * dt), "release_s": release,
            "longest_false_s": longest,
            "latched": bool(latched), "latched_at_end": at_end}


@nb.njit(cache=True)
def _detector_counts(flags, dist, quiet, near, before, cr, window, pr, pf):
    """The counted figures of each detector's flag (:func:`compute_metrics`, :func:`flag_figures`).

    ``flags`` (D, N) bool; ``dist``, ``quiet``, ``near``, ``before`` (N,) bool: the truth to flag,
    the quiet samples (:func:`quiet_mask`), the samples near a ``dist`` stretch
    (:func:`_near_positive`), the samples before the first onset; ``cr``: the contacts' onsets;
    ``window``: samples of the latency window; ``pr``, ``pf``: the edges of ``dist``.

    Returns ``counts`` (D, 7): samples up and disturbed, up and quiet, rising edges of up and quiet,
    any up before the onset, false stretches (up stretches with no sample near), samples up and
    not near, the longest run of those; ``first`` (D, len(cr)): samples from each onset to the
    first flag within the window (-1: none); ``down`` (D, len(pr)): samples from each ``dist``
    stretch's end until the flag is down (-1: not before the next stretch or the end; -2: left
    out, the flag never up during it or the stretch lasting to the end).
    """
    D, n = flags.shape
    counts = np.zeros((D, 7), np.int64)
    first = np.full((D, cr.shape[0]), -1, np.int64)
    down = np.full((D, pr.shape[0]), -2, np.int64)
    for d in range(D):
        f = flags[d]
        tp = fp = rises = before_up = n_false = far = longest = run = 0
        prev_q = False
        up = False
        up_near = False
        for i in range(n):
            fi = f[i]
            if fi and dist[i]:
                tp += 1
            q = fi and quiet[i]
            if q:
                fp += 1
                if not prev_q:
                    rises += 1
            prev_q = q
            if fi and before[i]:
                before_up = 1
            if fi:
                if not up:
                    up = True
                    up_near = False
                if near[i]:
                    up_near = True
                    run = 0
                else:
                    far += 1
                    run += 1
                    longest = max(longest, run)
            else:
                if up and not up_near:
                    n_false += 1
                up = False
                run = 0
        if up and not up_near:
            n_false += 1
        counts[d, 0], counts[d, 1], counts[d, 2], counts[d, 3] = tp, fp, rises, before_up
        counts[d, 4], counts[d, 5], counts[d, 6] = n_false, far, longest
        for j in range(cr.shape[0]):
            k = cr[j]
            for i in range(k, min(k + window, n)):
                if f[i]:
                    first[d, j] = i - k
                    break
        for j in range(pr.shape[0]):
            a, b = pr[j], pf[j]
            if b >= n:
                continue
            seen = False
            for i in range(a, b):
                if f[i]:
                    seen = True
                    break
            if not seen:
                continue
            stop = pr[j + 1] if j + 1 < pr.shape[0] else n
            down[d, j] = -1
            for i in range(b, stop):
                if not f[i]:
                    down[d, j] = i - b
                    break
    return counts, first, down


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


@nb.njit(cache=True)
def _rise_candidates(est, true, k0, frac):
    """Samples from ``k0`` on where the projection of ``est`` (N, 3) on ``true`` (N, 3) may reach
    ``frac`` of the truth: the test of :func:`_rise_time` with a margin (1e-9 relative, far above
    the rounding of any order of summation), so that every sample passing it is one of these."""
    n = est.shape[0]
    out = np.empty(max(n - k0, 0), np.int64)
    m = 0
    for k in range(k0, n):
        e0, e1, e2 = est[k, 0], est[k, 1], est[k, 2]
        t0, t1, t2 = true[k, 0], true[k, 1], true[k, 2]
        nn = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        proj = e0 * t0 + e1 * t1 + e2 * t2
        slack = 1e-9 * (abs(e0) * abs(t0) + abs(e1) * abs(t1) + abs(e2) * abs(t2)) + 1e-12
        if nn > 1e-9 * (1 - 1e-6) and proj >= frac * nn * nn - slack - 1e-9 * nn * nn:
            out[m] = k
            m += 1
    return out[:m]


def _rise_time(t, est, true, onset, frac=0.6321205588285577):
    """First time after ``onset`` the estimate's projection on the truth reaches ``frac`` of it."""
    k0 = int(np.searchsorted(t, onset))
    # candidates found in one pass with a margin, each then tested sample by sample as defined
    # (the same figure as a scan of every sample: a sample that passes is always a candidate)
    cand = _rise_candidates(np.ascontiguousarray(est, dtype=float), np.ascontiguousarray(true, dtype=float),
                            k0, float(frac))
    for k in cand:
        n = np.linalg.norm(true[k])
        if n > 1e-9 and est[k] @ true[k] / n >= frac * n:
            return float(t[k] - onset)
    return math.nan


def _wind_metrics(log, t, contact, settle, start: float = 0.0) -> dict:
    """Wind estimate and discrimination figures (runs with a wind estimator); the wind's errors
    over the samples from ``settle`` (s) after the first and from ``start`` (s) on."""
    w_t, w_e = log.vec("true_wind_W"), log.vec("est_wind_W")
    e = w_e - w_t
    sp_t = np.linalg.norm(w_t[:, :2], axis=1)
    late = (t >= t[0] + settle) & (t >= start)
    # a flight shorter than the settling window has no sample to score: NaN
    speed_err = (np.linalg.norm(w_e, axis=1) - np.linalg.norm(w_t, axis=1))[late]
    out = {"wind_rmse_m_s": _rmse(e[late]),
           "wind_speed_rmse_m_s": float(np.sqrt(np.mean(speed_err**2))) if speed_err.size else math.nan}
    ang = np.degrees(np.abs(np.angle(np.exp(1j * (np.arctan2(w_e[:, 1], w_e[:, 0])
                                                   - np.arctan2(w_t[:, 1], w_t[:, 0]))))))
    sel = late & (sp_t > 2.0)
    out["wind_direction_err_deg"] = float(np.sqrt(np.mean(ang[sel] ** 2))) if sel.any() else math.nan
    fc_t, fc_e = log.vec("true_f_contact_W"), log.vec("est_f_contact_W")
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
    if "est_drag_learnt" in log.names:  # online adaptation: the model's terms as learnt at the end
        from .schema import MODEL_TERMS

        for c in MODEL_TERMS:
            out[f"model_scale_{c}"] = float(log[f"est_model_scale_{c}"][-1])
            out[f"model_scale_std_{c}"] = float(log[f"est_model_scale_std_{c}"][-1])
        out["drag_learnt_s"] = float(log["est_drag_learnt"][-1])
    return out


def _sq(e: np.ndarray) -> np.ndarray:
    """Squared norms of the rows of ``e`` (N, 3): what :func:`_rmse` and :func:`_maxerr` reduce."""
    return np.sum(e * e, axis=-1)


def _rms_of(sq: np.ndarray) -> float:
    """:func:`_rmse` of the rows whose squared norms are ``sq`` (``np.mean``: the same sum over the
    same count)."""
    return math.sqrt(float(sq.sum() / sq.size)) if sq.size else math.nan


def _max_of(sq: np.ndarray) -> float:
    """:func:`_maxerr` of the rows whose squared norms are ``sq`` (the square root is monotonic)."""
    return math.sqrt(float(sq.max())) if sq.size else math.nan


def compute_metrics(log, cfg, info: dict, *, _vectors=None) -> dict:
    """Metrics of one run (flat dict, JSON-ready; NaN where not applicable).

    ``log``: the run's log, a DataFrame or a mapping column name -> (N,) array (the same columns;
    :mod:`aerowrench.sim.compiled` gives its arrays before they become the DataFrame, and in
    ``_vectors`` the (N, 3) C-contiguous arrays of some vector columns, e.g. ``"true_p_W"``: the
    same numbers as the columns).
    """
    log = _Columns(log, _vectors)
    t = log["t"]
    N = len(t)
    dt = float(t[1] - t[0]) if N > 1 else cfg.dt_control
    f_t, f_e = log.vec("true_f_ext_W"), log.vec("est_f_ext_W")
    m_t, m_e = log.vec("true_m_ext_B"), log.vec("est_m_ext_B")
    K = _min_gain(cfg)
    settle = 3.0 / K
    dist = log["true_disturbed"]
    ok = np.ones(N, dtype=bool)
    r, f = edges(dist)
    for k in (*r, *f):
        tk = t[min(k, N - 1)]
        ok &= ~((t >= tk) & (t < tk + settle))
    sq_f, sq_m = _sq(f_e - f_t), _sq(m_e - m_t)
    sq_f_ok, sq_m_ok = sq_f[ok], sq_m[ok]
    m = {
        "duration_s": float(t[-1] + dt),
        "estimator": info.get("estimator"),
        "vehicle": info.get("vehicle"),
        "plant": info.get("plant"),
        "settle_window_s": settle,
        "force_rmse_N": _rms_of(sq_f_ok),
        "force_max_err_N": _max_of(sq_f_ok),
        "torque_rmse_Nm": _rms_of(sq_m_ok),
        "torque_max_err_Nm": _max_of(sq_m_ok),
        "force_rmse_all_N": _rms_of(sq_f),
        "torque_rmse_all_Nm": _rms_of(sq_m),
    }
    if r.size:
        t0 = t[r[0]]
        m["force_rise_time_63_s"] = _rise_time(t, f_e, f_t, t0)
        m["torque_rise_time_63_s"] = _rise_time(t, m_e, m_t, t0)
    else:
        m["force_rise_time_63_s"] = math.nan
        m["torque_rise_time_63_s"] = math.nan

    p_t = log.vec("true_p_W")
    p_r = log.vec("ref_p_W")
    err = np.linalg.norm(p_t - p_r, axis=-1)
    m["position_rmse_m"] = _rms_of(err**2)
    m["position_max_err_m"] = float(np.max(err))
    m["position_final_err_m"] = float(err[-1])
    m["recovery_time_s"] = recovery_time(t, err)
    if f.size:
        t_end = float(t[f[-1] - 1] + dt) if f[-1] < N else float(t[-1] + dt)
    else:
        t_end = math.nan
    m["disturbance_end_s"] = t_end

    contact = log["true_contact"]
    cr, cf = edges(contact)
    if info.get("discrimination"):
        # with an aerodynamic model the detectors look for contact, not for any wrench
        dist, r, f = contact, cr, cf
        m.update(_wind_metrics(log, t, contact, settle, getattr(cfg, "wind_metrics_from", 0.0)))
    dist = np.asarray(dist, dtype=bool)
    quiet = _quiet(t, dist, K, -math.inf, f)  # quiet_mask(t, dist, K); r, f: the edges of dist
    n_quiet, n_dist = int(np.count_nonzero(quiet)), int(np.count_nonzero(dist))
    undist_min = n_quiet * dt / 60.0
    near = _near_positive(t, dist, CONTACT_TOL_S, (r, f))
    before_onset = t < (t[r[0]] if r.size else math.inf)
    window = int(round(LATENCY_WINDOW_S / dt)) + 1
    names = _detector_names(log.names)
    flags = np.empty((len(names), N), dtype=bool)
    for i, name in enumerate(names):
        flags[i] = log[f"det_{name}_flag"]
    near_b, pr, pf, _ = near
    counts, first, down = _detector_counts(flags, dist, quiet, near_b, before_onset, cr, window, pr, pf)
    exposure_s = float((N - np.count_nonzero(near_b)) * dt)  # flag_figures' exposure, every detector
    for i, name in enumerate(names):
        n_tp, n_fp, n_fa, before, n_false, n_far, longest = (int(c) for c in counts[i])
        lat = [float(k * dt) if k >= 0 else math.inf for k in first[i]]
        m[f"{name}_detection_latency_s"] = max(lat) if lat else math.nan
        m[f"{name}_detection_latencies_s"] = lat
        m[f"{name}_true_positive_samples"] = n_tp
        m[f"{name}_false_positive_samples"] = n_fp
        m[f"{name}_false_alarm_events"] = n_fa
        m[f"{name}_false_alarms_per_min"] = float(n_fa / undist_min) if undist_min > 0 else math.nan
        m[f"{name}_detected_before_onset"] = bool(before)
        # the mean of the flag over the disturbed samples (an exact count over a count)
        m[f"{name}_recall"] = float(n_tp / n_dist) if n_dist else math.nan
        # flag_figures(t, flag, dist)
        m[f"{name}_false_stretches"] = n_false
        m[f"{name}_false_stretches_per_hour"] = (n_false / (exposure_s / 3600.0) if exposure_s > 0
                                                 else math.nan)
        m[f"{name}_false_flag_s"] = float(n_far * dt)
        m[f"{name}_release_times_s"] = [float(k * dt) if k >= 0 else math.inf for k in down[i] if k != -2]
        m[f"{name}_latched"] = bool(float(longest * dt) > LATCH_S)
    m["wall_time_s"] = float(info.get("wall_time_s", math.nan))
    m["wall_s_per_sim_s"] = m["wall_time_s"] / m["duration_s"]
    m["realtime_factor"] = m["duration_s"] / m["wall_time_s"] if m["wall_time_s"] > 0 else math.nan
    return m
