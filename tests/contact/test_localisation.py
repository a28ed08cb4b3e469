"""Contact localisation (SPEC §6): hull geometry, line of action, the particle filter, a random sweep.

The sweep runs the filter directly on exact contact wrenches of random hull points with random
pushing directions, shaped by the estimator's own first-order response (gain K = 8/s, what the
MuJoCo contact scenarios use) and corrupted by the estimator's noise: an AR(1) process with the
estimator's filter pole whose covariance is the one :func:`calibrate_noise` measures for the hybrid
estimator under the realistic sensors, plus a constant offset of the same size per point (the
sensor biases). Requirement (issue 5): median error ≤ 3 cm, converged within 0.5 s of onset.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerowrench.contact.detection import calibrate_noise
from aerowrench.contact.localisation import (
    ContactLocaliser,
    ContactParticleFilter,
    Hull,
    VehicleGeometry,
    candidate_points,
    disturbance_contact_point,
    line_of_action,
    localisation_metrics,
    vehicle_hull,
)
from aerowrench.estimation.wrench import EstimatorGains
from aerowrench.sensors import REALISTIC
from aerowrench.vehicle import HEAVY, LARGE, SEED

DT = 0.01
K = 8.0


@pytest.fixture(scope="module")
def hull():
    return vehicle_hull(SEED)


def _inward_direction(rng, n, max_angle):
    """A random unit vector within ``max_angle`` of ``-n``."""
    while True:
        d = rng.standard_normal(3)
        d /= np.linalg.norm(d)
        if -d @ n >= math.cos(max_angle):
            return d


def test_hull_is_convex_and_outward(hull):
    V = hull.vertices_B
    assert np.all(hull.contains(V, tol=1e-9))
    assert np.all(hull.distance_outside(V) > -1e-9)  # every vertex is on the surface
    assert hull.contains(hull.centroid)
    # normals point away from the centroid, faces are wound counter-clockwise seen from outside
    c = V[hull.faces].mean(1)
    assert np.all(np.einsum("ij,ij->i", c - hull.centroid, hull.normals) > 0)
    a, b, d = (V[hull.faces[:, i]] for i in range(3))
    assert np.all(np.einsum("ij,ij->i", np.cross(b - a, d - a), hull.normals) > 0)
    # the seed's shape: arm ends 0.2625 m out, 2 cm box below/above
    np.testing.assert_allclose(V[:, 0].max(), 0.25 + 0.0125, atol=1e-12)
    np.testing.assert_allclose(V[:, 2].max(), 0.02, atol=1e-12)


def test_guards_enlarge_the_hull():
    g = VehicleGeometry.from_params(SEED, guards=True)
    h = Hull(g.hull_points())
    assert h.vertices_B[:, 0].max() == pytest.approx(0.25 + 1.1 * SEED.rotor_radius)
    for p in (LARGE, HEAVY):  # other layouts (heights, six arms) build too
        assert vehicle_hull(p).n_faces > 20


def test_projection_and_sampling_stay_on_the_surface(hull):
    rng = np.random.default_rng(0)
    p, f = hull.sample_surface(500, rng)
    assert np.all(np.abs(hull.distance_outside(p)) < 1e-9)
    q, g = hull.project(rng.normal(0, 0.3, (500, 3)))
    assert np.all(np.abs(hull.distance_outside(q)) < 1e-9)
    # the face index returned is the face the point lies on
    np.testing.assert_allclose(np.einsum("ij,ij->i", q, hull.normals[g]), hull.offsets[g], atol=1e-9)


def test_entry_point_of_the_line_of_action_is_the_contact(hull):
    """Exact wrench of a push at c: c lies on the line of action and is where it enters the hull."""
    rng = np.random.default_rng(1)
    pts, faces = hull.sample_surface(200, rng)
    for c, fi in zip(pts, faces, strict=True):
        f = rng.uniform(0.2, 5.0) * _inward_direction(rng, hull.normals[fi], math.radians(60))
        m = np.cross(c, f)
        c0, u = line_of_action(f, m)
        assert abs(np.linalg.norm(np.cross(c - c0, u))) < 1e-12  # on the line
        entry, exit_ = candidate_points(hull, f, m)
        np.testing.assert_allclose(entry, c, atol=1e-9)
        assert (exit_ - entry) @ f > 0


def test_line_missing_the_hull_gives_no_candidate(hull):
    f = np.array([0.0, 0.0, 1.0])
    m = np.cross([1.0, 1.0, 0.0], f)  # a line through (1, 1, z): far outside
    assert candidate_points(hull, f, m) is None


def test_filter_ignores_weak_samples_and_is_seeded(hull):
    pf = ContactParticleFilter(hull, seed=3)
    assert pf.update([0.01, 0.0, 0.0], [0.0, 0.0, 0.0]) is None
    c = np.array([0.2625, 0.0, 0.0])
    f = np.array([-1.0, 0.0, 0.3])
    a = [ContactParticleFilter(hull, seed=3).update(f, np.cross(c, f)) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])


def _sweep(hull, n_points=60, seconds=1.0, seed=7):
    cov = calibrate_noise("hybrid", SEED, REALISTIC, EstimatorGains(K, K), DT)
    Lc = np.linalg.cholesky(cov)
    rho = math.exp(-K * DT)
    rng = np.random.default_rng(seed)
    pts, faces = hull.sample_surface(n_points, rng)
    steps = int(round(seconds / DT))
    t = (np.arange(steps) + 1) * DT
    errs = np.empty((n_points, steps))
    for i, (c, fi) in enumerate(zip(pts, faces, strict=True)):
        f = rng.uniform(0.5, 3.0) * _inward_direction(rng, hull.normals[fi], math.atan(0.8))
        w = np.concatenate([f, np.cross(c, f)])
        pf = ContactParticleFilter(hull, seed=i)
        bias = Lc @ rng.standard_normal(6)
        e = Lc @ rng.standard_normal(6)
        for k in range(steps):
            e = rho * e + math.sqrt(1 - rho**2) * (Lc @ rng.standard_normal(6))
            y = (1 - math.exp(-K * t[k])) * w + bias + e
            est = pf.update(y[:3], y[3:])
            errs[i, k] = np.nan if est is None else np.linalg.norm(est - c)
    return t, errs


def test_sweep_of_random_hull_points(hull):
    t, errs = _sweep(hull)
    final = errs[:, -1]
    at_half = errs[:, int(round(0.5 / DT)) - 1]
    late = errs[:, t >= 0.5]
    conv = []
    for e in errs:
        bad = np.flatnonzero(~(e <= 0.03))
        conv.append(0.0 if bad.size == 0 else (math.inf if bad[-1] == len(e) - 1 else t[bad[-1] + 1]))
    conv = np.array(conv)
    print(f"\nlocalisation sweep, {len(errs)} points: error at 0.5 s median "
          f"{1e3 * np.median(at_half):.1f} mm, "
          f"p90 {1e3 * np.percentile(at_half, 90):.1f} mm, max {1e3 * at_half.max():.1f} mm; at 1 s median "
          f"{1e3 * np.median(final):.1f} mm, max {1e3 * final.max():.1f} mm; convergence (≤ 3 cm for good) "
          f"median {np.median(conv):.2f} s, p90 {np.percentile(conv, 90):.2f} s, max {conv.max():.2f} s")
    assert np.median(late) <= 0.03
    assert np.median(at_half) <= 0.03
    assert np.percentile(at_half, 90) <= 0.03
    assert np.median(conv) <= 0.5
    assert np.mean(conv <= 0.5) >= 0.9


def test_localiser_gating_and_reset(hull):
    loc = ContactLocaliser(hull, reset_after=0.05)
    c = np.array([0.0, 0.2625, 0.0])
    f = np.array([0.0, -1.0, 0.0])
    e, s = loc.step(f, np.cross(c, f), False, DT)
    assert np.all(np.isnan(e)) and np.all(np.isnan(s))
    for _ in range(20):
        e, s = loc.step(f, np.cross(c, f), True, DT)
    assert np.linalg.norm(e - c) < 0.01 and np.all(s < 0.02)
    for _ in range(10):
        loc.step(f, np.cross(c, f), False, DT)
    assert not loc.filter.initialised


def test_disturbance_contact_point():
    P = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    F = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    np.testing.assert_allclose(disturbance_contact_point(F, 0 * F, P, [True, False]), P[0])
    np.testing.assert_allclose(disturbance_contact_point(F, 0 * F, P, [True, True]), (P[0] + 3 * P[1]) / 4)
    assert disturbance_contact_point(0 * F, 0 * F, P, [True, True]) is None


def test_localisation_metrics_on_a_synthetic_log():
    import pandas as pd

    t = np.arange(300) * DT
    on = (t >= 1.0) & (t < 2.5)
    tru = np.where(on[:, None], [0.2, 0.0, 0.0], np.nan)
    est = np.where(on[:, None], [0.2, 0.0, 0.0], np.nan)
    est[100:120] = [0.3, 0.0, 0.0]  # 10 cm off for the first 0.2 s
    df = pd.DataFrame({"t": t, "true_contact": on})
    for i, c in enumerate("xyz"):
        df[f"true_contact_point_B_{c}"] = tru[:, i]
        df[f"est_contact_point_B_{c}"] = est[:, i]
    m = localisation_metrics(df)
    assert m["contact_location_convergence_s"] == pytest.approx(0.2)
    assert m["contact_location_median_err_m"] == pytest.approx(0.0)
