"""Whole-log figures in bounded memory: one pass before the observer, one beside it.

A long log is read block by block (:mod:`aerowrench.io.chunks`), so nothing here may hold one
number per row of it:

- :class:`LogScan` (before the observer) keeps what the noise calibration and the vehicle checks
  need: the clock, the first differences of the sensors and a sample of rows, each at most
  :data:`SAMPLE_ROWS` rows (every row of a shorter log, so its figures are exact; a uniform
  subsample of a longer one);
- :class:`StreamMetrics` (beside the observer) computes the figures of ``estimate``'s
  ``metrics.json`` as the estimates come: counts and extremes exactly, medians on a uniform
  subsample of at most :data:`SAMPLE_ROWS` values; a row's "near a transition" status is settled
  once the log has gone 1 s past it, so only the last second of rows is held.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

#: At most this many rows are kept for a median (every row of a shorter stream).
SAMPLE_ROWS = 1 << 16
#: Steady flight excludes rows within this time (s, open interval) of a contact flag's transition.
NEAR_CONTACT_S = 1.0
#: The agreement with PX4's landed flag excludes rows within this time (s, closed) of its transitions.
NEAR_PX4_S = 0.5


class Thinned:
    """A uniform subsample of a stream of rows: every ``stride``-th row, at most ``cap`` of them.

    The stride starts at 1 and doubles whenever more than ``cap`` rows would be kept, so the rows
    kept are those whose index in the stream is a multiple of the stride: all of a short stream,
    evenly spread over a long one, the same whatever the blocks the stream came in.
    """

    def __init__(self, cap: int = SAMPLE_ROWS):
        self.cap, self.stride, self.n = int(cap), 1, 0
        self._parts: list[np.ndarray] = []
        self._kept = 0

    def add(self, rows) -> None:
        rows = np.asarray(rows)
        sel = rows[(-self.n) % self.stride::self.stride]
        self.n += len(rows)
        if len(sel):
            self._parts.append(np.array(sel))  # a copy: a view would keep the whole block alive
            self._kept += len(sel)
        while self._kept > self.cap:
            kept = self.values()[::2]
            self._parts, self._kept, self.stride = [kept], len(kept), 2 * self.stride

    def values(self) -> np.ndarray:
        if not self._parts:
            return np.empty(0)
        if len(self._parts) > 1:
            self._parts = [np.concatenate(self._parts)]
        return self._parts[0]


def robust_sigma(d: np.ndarray) -> np.ndarray:
    """White-noise sigma per column from first differences ``d`` (N, k): ``1.4826·MAD(d)/√2``,
    over each column's finite values (NaN for a column without any)."""
    if np.isfinite(d).all():
        return 1.4826 * np.median(np.abs(d - np.median(d, axis=0)), axis=0) / math.sqrt(2.0)
    d = np.where(np.isfinite(d), d, np.nan)
    with warnings.catch_warnings():  # an all-NaN column is NaN: the caller says what is missing
        warnings.simplefilter("ignore", RuntimeWarning)
        return 1.4826 * np.nanmedian(np.abs(d - np.nanmedian(d, axis=0)), axis=0) / math.sqrt(2.0)


class LogScan:
    """What the calibration and the vehicle checks read of a whole log, gathered block by block.

    Feed the blocks (:class:`~aerowrench.io.MeasurementLog`, in order) to :meth:`add`; the scan
    then stands in for the log where only these are read: ``len``, :attr:`meta`, :attr:`duration`,
    :attr:`dt_median`, :meth:`noise_sigmas` and the sampled rows (:attr:`t`, :attr:`acc_B`,
    :attr:`gyro_B`, :attr:`omega`).
    """

    def __init__(self, cap: int = SAMPLE_ROWS):
        self._diffs = Thinned(cap)  # rows (dt, d acc (3), d gyro (3), d omega (n))
        self._rows = Thinned(cap)  # rows (t, acc (3), gyro (3), omega (n))
        self._last: np.ndarray | None = None
        self.n = 0
        self.t_first = self.t_second = self.t_last = math.nan
        self.n_rotors: int | None = None
        self.has_omega = True
        self.acc_any_finite = False
        #: the largest finite Σϖ² of a row (rad²/s²), 0 without any
        self.omega2_top = 0.0
        self.meta: dict = {}
        self._warnings: list[str] = []

    @classmethod
    def of(cls, log) -> LogScan:
        """The scan of a log in memory (a scan is returned as it is)."""
        if isinstance(log, cls):
            return log
        s = cls()
        s.add(log)
        return s

    def add(self, blk) -> None:
        t = np.asarray(blk.t, dtype=float)
        m = len(t)
        self._warnings += blk.meta.get("warnings", [])
        self.meta = self.meta or dict(blk.meta)
        self.meta["warnings"] = list(dict.fromkeys(self._warnings))
        if m == 0:
            return
        om = None if blk.omega is None else np.asarray(blk.omega, dtype=float)
        if om is None:
            self.has_omega = False
        elif self.n_rotors is None:
            self.n_rotors = om.shape[1]
        n = self.n_rotors or 0
        acc = np.asarray(blk.acc_B, dtype=float)
        row = np.empty((m, 7 + n))
        row[:, 0] = t
        row[:, 1:4] = acc
        row[:, 4:7] = np.asarray(blk.gyro_B, dtype=float)
        if n:
            row[:, 7:] = om if om is not None else np.nan
        self.acc_any_finite |= bool(np.isfinite(acc).any())
        if om is not None:
            with np.errstate(over="ignore", invalid="ignore"):
                om2 = (om ** 2).sum(1)
            ok = np.isfinite(om2)
            if ok.any():
                self.omega2_top = max(self.omega2_top, float(om2[ok].max()))
        if self.n == 0:
            self.t_first = float(t[0])
        if self.n <= 1 and self.n + m >= 2:
            self.t_second = float(t[1 - self.n])
        self.t_last = float(t[-1])
        full = row if self._last is None else np.concatenate([self._last[None], row])
        with np.errstate(over="ignore", invalid="ignore"):
            self._diffs.add(np.diff(full, axis=0))
        self._rows.add(row)
        self._last = row[-1].copy()
        self.n += m

    def __len__(self) -> int:
        return self.n

    @property
    def duration(self) -> float:
        """Last minus first time stamp (s); 0 for fewer than 2 rows."""
        return self.t_last - self.t_first if self.n > 1 else 0.0

    @property
    def dt_median(self) -> float:
        """Median time step (s)."""
        return float(np.median(self._diffs.values()[:, 0]))

    def noise_sigmas(self) -> tuple[float, float, float]:
        """White-noise sigmas of the accelerometer (m/s²; 0 without one), gyro (rad/s) and rotor
        speeds (rad/s; 0 without them), each the mean over its axes of :func:`robust_sigma`."""
        d = self._diffs.values()
        acc = float(np.mean(robust_sigma(d[:, 1:4]))) if self.acc_any_finite else 0.0
        gyr = float(np.mean(robust_sigma(d[:, 4:7])))
        om = float(np.mean(robust_sigma(d[:, 7:]))) if self.has_omega and self.n_rotors else 0.0
        return acc, gyr, om

    # the sampled rows, as a log's columns
    @property
    def t(self) -> np.ndarray:
        return self._rows.values()[:, 0]

    @property
    def acc_B(self) -> np.ndarray:
        return self._rows.values()[:, 1:4]

    @property
    def gyro_B(self) -> np.ndarray:
        return self._rows.values()[:, 4:7]

    @property
    def omega(self) -> np.ndarray | None:
        return self._rows.values()[:, 7:] if self.has_omega and self.n_rotors else None


def _near(t: np.ndarray, times: np.ndarray, width: float, closed: bool = False) -> np.ndarray:
    """``t`` within ``width`` of any of ``times`` (``< width``, or ``<= width`` when ``closed``)."""
    if len(times) == 0:
        return np.zeros(len(t), bool)
    ts = np.sort(np.asarray(times, dtype=float))
    i = np.searchsorted(ts, t)
    d = np.minimum(np.abs(t - ts[np.clip(i - 1, 0, len(ts) - 1)]), np.abs(t - ts[np.clip(i, 0, len(ts) - 1)]))
    return d <= width if closed else d < width


_TAIL = ("t", "fn", "fz", "contact", "landed", "om2", "px")


class StreamMetrics:
    """The figures of an estimated log, fed block by block (:meth:`add`), read at the end (:meth:`result`).

    Parameters
    ----------
    weight : float
        The vehicle's weight ``m·g`` (N; N/kg for a mass-normalised vehicle): forces are reported as
        fractions of it.
    omega2_top : float
        The log's largest Σϖ² (:attr:`LogScan.omega2_top`): rows below 5 % of it are "idle".
    dt : float
        The observer's nominal step (s): the steady-flight time is counted in it.
    """

    def __init__(self, weight: float, omega2_top: float, dt: float, cap: int = SAMPLE_ROWS):
        self.W, self.top, self.dt = float(weight), float(omega2_top), float(dt)
        self.n = 0
        self.contact_n = self.landed_n = 0
        self.steady_n, self.steady_max, self.steady_sum2 = 0, -math.inf, 0.0
        self.idle_n = self.idle_contact_n = 0
        self._idle_up = Thinned(cap)
        self.wind_max = -math.inf
        self._wind = Thinned(cap)
        self.cp_n = 0
        self._cp = Thinned(cap)
        self.has_wind = self.has_cp = self.has_px4 = False
        self.model_scale, self.drag_learnt, self.model_scale_std = None, 0.0, None
        self.px_use_n = self.px_agree_n = 0
        self._prev: dict = {}
        self._tail: dict[str, np.ndarray] | None = None
        self._contact_times: list[float] = []
        self._px_times: list[float] = []
        #: PX4's transitions (t, landed?), and ours into each state (t)
        self.px4_transitions: list[tuple[float, bool]] = []
        self._ours: dict[bool, list[np.ndarray]] = {True: [], False: []}

    @staticmethod
    def _edges(flag: np.ndarray, first: bool | None) -> np.ndarray:
        """Rows of ``flag`` that differ from the row before (the block's first row: from ``first``,
        None for the log's first row, which is no transition)."""
        prev = np.empty(len(flag), bool)
        prev[1:] = flag[:-1]
        if len(flag):
            prev[0] = flag[0] if first is None else first
        return np.flatnonzero(flag != prev)

    def add(self, t, f_ext_W, contact, landed, omega2, px4=None, wind_speed=None,
            contact_point_B=None, model_scale=None, drag_learnt=None, model_scale_std=None) -> None:
        """One block of estimates: ``t`` (N,) s, ``f_ext_W`` (N, 3) N, flags ``contact`` / ``landed``
        (N,), Σϖ² ``omega2`` (N,), PX4's landed flag (N,) (1/0/NaN) or None, the wind speed (N,) m/s
        or None, the contact point (N, 3) m body FRD or None, the model's learnt terms (N, 5)
        (``est_model_scale_*``), the drag's learning time (N,) s and the terms' 1-sigma (N, 5)
        (``est_model_scale_std_*``) or None (online adaptation)."""
        t = np.asarray(t, dtype=float)
        if len(t) == 0:
            return
        if model_scale is not None:  # the terms as learnt at the end of the log (so far)
            self.model_scale = np.asarray(model_scale, dtype=float)[-1].tolist()
            self.drag_learnt = float(np.asarray(drag_learnt, dtype=float)[-1])
            self.model_scale_std = np.asarray(model_scale_std, dtype=float)[-1].tolist()
        F = np.asarray(f_ext_W, dtype=float)
        contact = np.asarray(contact, bool)
        landed = np.asarray(landed, bool)
        self.n += len(t)
        self.contact_n += int(contact.sum())
        self.landed_n += int(landed.sum())
        # a contact flag up from the first row counts as a transition there (as at the log's end)
        c_prev = self._prev.get("contact", False)
        self._contact_times += t[self._edges(contact, c_prev)].tolist()
        if wind_speed is not None:
            self.has_wind = True
            w = np.asarray(wind_speed, dtype=float)
            self.wind_max = max(self.wind_max, float(np.max(w)))
            self._wind.add(w)
        if contact_point_B is not None:
            self.has_cp = True
            c = np.asarray(contact_point_B, dtype=float)
            c = c[np.all(np.isfinite(c), axis=1)]
            self.cp_n += len(c)
            self._cp.add(c)
        px = None
        if px4 is not None:
            self.has_px4 = True
            px = np.asarray(px4, dtype=float)
            pxb = px > 0.5
            for k in self._edges(pxb, self._prev.get("px4")):
                self._px_times.append(float(t[k]))
                self.px4_transitions.append((float(t[k]), bool(pxb[k])))
            self._prev["px4"] = bool(pxb[-1])
        ours = self._edges(landed, self._prev.get("landed"))
        for state in (True, False):
            self._ours[state].append(t[ours[landed[ours] == state]])
        self._prev["contact"], self._prev["landed"] = bool(contact[-1]), bool(landed[-1])
        with np.errstate(over="ignore", invalid="ignore"):
            fn = np.linalg.norm(F, axis=1) / self.W
        blk = {"t": t, "fn": fn, "fz": F[:, 2], "contact": contact, "landed": landed,
               "om2": np.asarray(omega2, dtype=float),
               "px": px if px is not None else np.full(len(t), np.nan)}
        tail = blk if self._tail is None else {k: np.concatenate([self._tail[k], blk[k]]) for k in _TAIL}
        # a row is settled once the log is a second past it: no later transition can be near it
        settled = int(np.searchsorted(tail["t"], t[-1] - NEAR_CONTACT_S, side="right"))
        self._settle({k: v[:settled] for k, v in tail.items()})
        self._tail = {k: v[settled:].copy() for k, v in tail.items()}

    def _settle(self, r: dict) -> None:
        t = r["t"]
        if len(t) == 0:
            return
        ct = np.asarray(self._contact_times)
        near = _near(t, ct, NEAR_CONTACT_S)
        steady = ~r["contact"] & ~near
        if steady.any():
            fn = r["fn"][steady]
            self.steady_n += int(steady.sum())
            self.steady_max = max(self.steady_max, float(np.max(fn)))
            self.steady_sum2 += float(np.sum(fn ** 2))
        om2 = np.where(np.isfinite(r["om2"]), r["om2"], np.nan)
        with np.errstate(invalid="ignore"):
            idle = om2 <= 0.05 * self.top if self.top > 0 else np.ones(len(t), bool)
        idle &= ~near
        if idle.any():
            self.idle_n += int(idle.sum())
            self.idle_contact_n += int(r["contact"][idle].sum())
            self._idle_up.add(-r["fz"][idle])
        if self.has_px4:
            px = r["px"]
            use = np.isfinite(px) & ~_near(t, np.asarray(self._px_times), NEAR_PX4_S, closed=True)
            self.px_use_n += int(use.sum())
            self.px_agree_n += int(np.sum(r["landed"][use] == (px[use] > 0.5)))
        # transitions earlier than a second before the first unsettled row matter no more
        horizon = float(t[-1]) - NEAR_CONTACT_S
        self._contact_times = [x for x in self._contact_times if x >= horizon]
        self._px_times = [x for x in self._px_times if x >= horizon]

    def result(self) -> dict:
        """The figures (``metrics.json`` fields), the stream being complete."""
        if self._tail is not None:
            tail, self._tail = self._tail, None
            if self._prev.get("contact"):  # a contact flag still up at the log's end ends there
                self._contact_times.append(float(tail["t"][-1]) if len(tail["t"]) else math.nan)
            self._settle(tail)
        W = self.W
        m = {"contact_fraction": self.contact_n / self.n if self.n else math.nan,
             "landed_fraction": self.landed_n / self.n if self.n else math.nan,
             "steady_flight_s": float(self.steady_n * self.dt),
             "steady_flight_max_force_frac_weight": self.steady_max if self.steady_n else math.nan,
             "steady_flight_rms_force_frac_weight": (math.sqrt(self.steady_sum2 / self.steady_n)
                                                     if self.steady_n else math.nan),
             "ground_idle_force_frac_weight": (float(np.median(self._idle_up.values())) / W
                                               if self.idle_n else math.nan),
             "ground_idle_contact_fraction": self.idle_contact_n / self.idle_n if self.idle_n else math.nan}
        if self.has_wind:
            m["wind_median_speed_m_s"] = float(np.median(self._wind.values()))
            m["wind_max_speed_m_s"] = self.wind_max
        if self.model_scale is not None:
            from ..sim.schema import MODEL_TERMS

            m["model_scale_final"] = dict(zip(MODEL_TERMS, self.model_scale, strict=True))
            m["model_scale_std_final"] = dict(zip(MODEL_TERMS, self.model_scale_std, strict=True))
            m["drag_learnt_s"] = self.drag_learnt
        if self.has_cp:
            m["contact_point_samples"] = self.cp_n
            m["contact_point_median_B"] = np.median(self._cp.values(), axis=0).tolist() if self.cp_n else None
        if self.has_px4:
            ours = {s: np.concatenate(v) if v else np.empty(0) for s, v in self._ours.items()}
            trans = []
            for tk, state in self.px4_transitions:
                o = ours[state]
                tj = float(o[np.argmin(np.abs(o - tk))]) if len(o) else math.nan
                trans.append({"px4_state": "landed" if state else "airborne", "px4_t_s": tk,
                              "ours_t_s": tj, "delay_s": tj - tk})
            m["px4_agreement"] = self.px_agree_n / self.px_use_n if self.px_use_n else math.nan
            m["transitions"] = trans
        else:
            m["px4_agreement"] = None
            m["transitions"] = []
        return m
