"""The aerodynamic model's domain (the estimated airspeed within ``1 + airspeed_margin`` of its
fitted range) on plants that are not the model: strong wind from the start, and contacts while the
estimate is off. Runs of ``mismatch_contact_1n`` (three 1 N contacts at 8, 15 and 22 s, 2 s each),
the observer adapting, as in ``benchmarks/bench_mismatch.py``."""

import math

import numpy as np
import pytest
from wind_runs import run_with_wind


def _run(seed: int, inflow: float, **validity):
    return run_with_wind("mismatch_contact_1n", seed, mismatch={"inflow_scale": inflow},
                         validity=validity or None, adapt=True)


def _contacts(log):
    """Per contact: (latency, release time, share of its samples flagged), s / s / 1."""
    t, on = log.t.to_numpy(), log.true_contact.to_numpy(bool)
    fl = log.det_contact_flag.to_numpy(bool)
    starts = np.flatnonzero(~on[:-1] & on[1:]) + 1
    ends = np.flatnonzero(on[:-1] & ~on[1:]) + 1
    out = []
    for s, e in zip(starts, ends, strict=False):
        up, down = np.flatnonzero(fl[s:]), np.flatnonzero(~fl[e:])
        out.append((t[s + up[0]] - t[s] if len(up) else math.inf,
                    t[e + down[0]] - t[e] if len(down) else math.inf, fl[s:e].mean()))
    return out


def _wind_speed_rmse(log, after: float = 0.6) -> float:
    t = log.t.to_numpy()
    true = np.linalg.norm(log[["true_wind_W_x", "true_wind_W_y", "true_wind_W_z"]].to_numpy(), axis=1)
    est = np.linalg.norm(log[["est_wind_W_x", "est_wind_W_y", "est_wind_W_z"]].to_numpy(), axis=1)
    return float(np.sqrt(np.mean((true - est)[t > after] ** 2)))


def test_a_strong_wind_from_the_start_is_acquired_although_the_first_estimate_is_out_of_range():
    """Seed 1032 on inflow ×0.7: 13 m/s of wind from t = 0. The filter's first update overshoots to
    20 m/s, beyond the domain (15 m/s with the default margin). The domain test used to keep the
    force out from there on, start-up included, and the filter, on the powers alone, stayed at
    15-16 m/s with 5 m/s of phantom downdraft: at 3.5 s it collapsed to 3 m/s and a phantom contact
    latched to the run's end (wind speed RMSE 7.39 m/s, no contact ever released). While converging
    the force is now used whatever the estimated airspeed: in range from the 13th sample (0.12 s;
    93 % of the start-up's samples), wind speed RMSE 1.04 m/s, the three contacts flagged and released in
    0.36, 0.47, 0.11 s (measured)."""
    r = _run(1032, 0.7)
    assert r.info.get("compiled")
    log = r.log
    t = log.t.to_numpy()
    assert log.est_model_valid.to_numpy(bool)[t < 1.5].mean() > 0.9
    assert _wind_speed_rmse(log) < 1.3
    c = _contacts(log)
    assert len(c) == 3 and all(lat <= 0.1 for lat, _, _ in c)
    assert max(rel for _, rel, _ in c) < 0.6
    assert not r.metrics["contact_latched"]


def test_a_confirmed_contact_stays_flagged_once_the_wind_tracks_it():
    """Seed 1029 on inflow ×0.7, third contact (1 N at 22 s, about 11 m/s): raised by the onset
    confirmation and held by the ``nis`` test (force NIS 12-21; the remainder test, after a brief
    rise, below its threshold). Once the flag has
    been up for 2/K the wind is tracked with the contact taken as known, and the force NIS with it
    taken out is small: counted on that, the confirmed run ended, the flag dropped 0.43 s in, the
    wind re-acquired and learnt the contact, and after it a phantom kept the flag up to the run's
    end. Counted against the wind alone (the known contact left in), the run goes on: 99 % of the
    contact's samples flagged, released 0.21 s after it ends (measured)."""
    c = _contacts(_run(1029, 0.7).log)
    lat, rel, share = c[2]
    assert lat <= 0.1 and share > 0.95 and rel < 0.3


def test_the_domain_covers_the_estimates_error_in_strong_wind():
    """Seed 1005 on inflow ×1.3, third contact (1 N at 22 s, about 13.5 m/s of true airspeed, the
    estimate 15-16 m/s). With the domain at 1.25 × the model's fitted range (15.05 m/s) the
    detectors were off and the contact was flagged 1.18 s late (41 % of its samples); at 1.4 × (the
    default, 16.9 m/s) it is flagged within 0.04 s, 98 % of its samples, released in 0.28 s
    (measured; 0.01 s, 99.5 % and 0.75 s before the hubs' velocities were in the model's torque)."""
    lat, rel, share = _contacts(_run(1005, 1.3).log)[2]
    assert lat <= 0.05 and share >= 0.975 and rel < 1.0
    lat, _, share = _contacts(_run(1005, 1.3, airspeed_margin=0.25).log)[2]
    assert lat == pytest.approx(1.2, abs=0.05) and share < 0.5
