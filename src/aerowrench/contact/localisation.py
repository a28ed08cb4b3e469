"""Contact localisation on the vehicle's convex hull (SPEC §6, s-CAFE style particle filter).

Conventions (SPEC §1): SI units; body frame FRD with its origin at the centre
of mass; every point and vector here is in the body frame unless its name
says otherwise (``f_W``).

A point contact at ``c_B`` with force ``f_B`` (no torsional friction) makes
the torque ``m_B = c_B × f_B`` about the CoM. From a wrench ``(f, m)`` the
contact point therefore lies on the line of action

    c(λ) = (f × m)/‖f‖² + λ f,

and a contact *pushes*: ``f`` points into the vehicle at ``c``, so of the two
points where the line crosses the convex hull the contact is the one where
the line enters it travelling along ``+f`` (:func:`candidate_points`). With
noisy estimated wrenches the line wobbles and a single crossing is
unreliable; :class:`ContactParticleFilter` keeps a cloud of hull surface
points, weighs each by how well ``c × f̂`` explains ``m̂`` and by whether
``f̂`` lies in the friction cone of the hull's inward normal there, and
resamples, so that the estimate converges over successive samples.

What lives here:

- :class:`VehicleGeometry` -- the collision shape of a vehicle generated from
  its :class:`~aerowrench.vehicle.VehicleParams` (a central box, one capsule
  per arm, optional rotor guards); the MuJoCo plant builds its collision
  geoms from the same object, so the hull used for localisation is the hull
  the simulator collides with.
- :class:`Hull` -- a convex polytope (vertices, triangular faces, outward
  normals) with vectorised line intersection, radial projection and surface
  sampling.
- :class:`ContactParticleFilter`, and :func:`localisation_metrics` for logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..vehicle import VehicleParams

__all__ = [
    "VehicleGeometry",
    "Hull",
    "vehicle_hull",
    "line_of_action",
    "candidate_points",
    "ContactParticleFilter",
    "ContactLocaliser",
    "disturbance_contact_point",
    "localisation_metrics",
    "LOCALISATION_COLUMNS",
]

#: log columns written when localisation runs (see :mod:`aerowrench.sim.schema`)
LOCALISATION_COLUMNS = ("true_contact_point_B", "est_contact_point_B", "est_contact_point_std_B")


# --------------------------------------------------------------------------- geometry


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if not (math.isfinite(n) and n > 0):
        raise ParameterError("direction", f"must be a non-zero finite vector, got {v!r}")
    return v / n


def _icosphere_dirs() -> np.ndarray:
    """The 12 vertices of an icosahedron plus its 20 face centres, unit vectors (32, 3)."""
    p = (1 + 5**0.5) / 2
    v = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p],
                  [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], dtype=float)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    from scipy.spatial import ConvexHull

    f = ConvexHull(v).simplices
    c = v[f].mean(1)
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    return np.vstack([v, c])


@dataclass(frozen=True)
class VehicleGeometry:
    """Collision shape of a multirotor, body frame FRD (m).

    Parameters
    ----------
    body_half_size : 3 floats
        Half extents of the central box, centred on the CoM (m).
    arm_radius : float
        Radius of the arm capsules (m). Arm ``i`` runs from ``(0, 0, z_i)``
        to the rotor hub ``r_i = (x_i, y_i, z_i)``; its rounded end reaches
        ``arm_radius`` beyond the hub.
    hubs : tuple of (x, y, z)
        Rotor hub positions (m), from ``VehicleParams.rotor_positions``.
    guards : bool
        Add a rotor guard per rotor: a flat cylinder (disc) of radius
        ``guard_radius`` and half height ``guard_half_height`` centred on the
        hub. Off by default (the presets have bare propellers, and a
        spinning propeller is not a rigid collider).
    guard_radius, guard_half_height : float
        Guard size (m).
    """

    body_half_size: tuple[float, float, float]
    arm_radius: float
    hubs: tuple[tuple[float, float, float], ...]
    guards: bool = False
    guard_radius: float = 0.0
    guard_half_height: float = 0.0

    def __post_init__(self):
        b = np.asarray(self.body_half_size, dtype=float)
        if b.shape != (3,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
            raise ParameterError("VehicleGeometry.body_half_size", f"must be 3 values > 0, got {b!r}")
        if not (math.isfinite(self.arm_radius) and self.arm_radius > 0):
            raise ParameterError("VehicleGeometry.arm_radius", f"must be > 0 m, got {self.arm_radius!r}")
        if self.guards and not (self.guard_radius > 0 and self.guard_half_height > 0):
            raise ParameterError("VehicleGeometry.guard_radius", "guards need guard_radius, "
                                 "guard_half_height > 0")

    @classmethod
    def from_params(cls, params: VehicleParams, guards: bool = False) -> VehicleGeometry:
        """The default shape of a vehicle, scaled by its arm length ``L`` (hub distance in x-y).

        Central box half sizes ``(0.2 L, 0.2 L, 0.08 L)``, arm radius ``0.05 L``;
        guards (if asked for) of radius ``1.1 × rotor radius``, half height ``0.04 L``.
        Seed vehicle (L = 0.25 m): a 10 × 10 × 4 cm box, 2.5 cm thick arms whose
        rounded ends reach 0.2625 m from the CoM.
        """
        r = params.r_B
        L = float(np.max(np.linalg.norm(r[:, :2], axis=1)))
        return cls(
            body_half_size=(0.2 * L, 0.2 * L, 0.08 * L),
            arm_radius=0.05 * L,
            hubs=tuple(tuple(float(x) for x in p) for p in r),
            guards=guards,
            guard_radius=1.1 * params.rotor_radius if guards else 0.0,
            guard_half_height=0.04 * L if guards else 0.0,
        )

    def primitives(self) -> list[dict]:
        """The collision primitives, body FRD: dicts with ``type`` box/capsule/cylinder.

        box: ``center``, ``half``; capsule: ``p0``, ``p1``, ``radius``;
        cylinder: ``center``, ``axis`` (unit), ``radius``, ``half_height``.
        """
        out = [{"type": "box", "name": "body", "center": np.zeros(3),
                "half": np.asarray(self.body_half_size, dtype=float)}]
        for i, h in enumerate(self.hubs):
            h = np.asarray(h, dtype=float)
            out.append({"type": "capsule", "name": f"arm{i}", "p0": np.array([0.0, 0.0, h[2]]), "p1": h,
                        "radius": float(self.arm_radius)})
        if self.guards:
            for i, h in enumerate(self.hubs):
                out.append({"type": "cylinder", "name": f"guard{i}", "center": np.asarray(h, dtype=float),
                            "axis": np.array([0.0, 0.0, 1.0]), "radius": float(self.guard_radius),
                            "half_height": float(self.guard_half_height)})
        return out

    def hull_points(self) -> np.ndarray:
        """Points whose convex hull approximates the shape's (P, 3), m, body FRD.

        Boxes give their corners; capsule ends are sampled with 38 directions
        (icosahedron vertices and face centres, plus the capsule's axis and
        the two directions normal to it, so the arm's end, top, bottom and
        sides are exact; elsewhere the polytope lies at most a few per cent of
        the radius inside the round end); cylinders with two 24-gons. The
        approximation is conservative (inside the true hull).
        """
        dirs = _icosphere_dirs()
        pts = []
        for p in self.primitives():
            if p["type"] == "box":
                s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
                pts.append(p["center"] + s * p["half"])
            elif p["type"] == "capsule":
                a = p["p1"] - p["p0"]
                a = a / np.linalg.norm(a) if np.linalg.norm(a) > 0 else np.array([1.0, 0.0, 0.0])
                b = np.cross(a, [0.0, 0.0, 1.0])
                b = b / np.linalg.norm(b) if np.linalg.norm(b) > 1e-9 else np.array([0.0, 1.0, 0.0])
                frame = np.vstack([a, -a, b, -b, np.cross(a, b), -np.cross(a, b)])
                for e in (p["p0"], p["p1"]):
                    pts.append(e + p["radius"] * np.vstack([dirs, frame]))
            else:
                a = p["axis"]
                u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
                u /= np.linalg.norm(u)
                v = np.cross(a, u)
                th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
                ring = p["radius"] * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)
                for sgn in (-1, 1):
                    pts.append(p["center"] + sgn * p["half_height"] * a + ring)
        return np.vstack(pts)


class Hull:
    """A convex polytope in the body frame: ``inside ⇔ normals @ x <= offsets``.

    Parameters
    ----------
    points : (P, 3) array, m
        Points whose convex hull this is (e.g. :meth:`VehicleGeometry.hull_points`).

    Attributes
    ----------
    vertices_B : (V, 3) hull vertices (m, body FRD)
    faces : (F, 3) int, vertex indices of each triangle, counter-clockwise seen from outside
    normals : (F, 3) outward unit normals
    offsets : (F,) plane offsets (m)
    areas : (F,) face areas (m²)
    centroid : (3,) a strictly interior point (the vertex mean), the centre of radial projection
    """

    def __init__(self, points):
        from scipy.spatial import ConvexHull

        pts = np.asarray(points, dtype=float)
        ch = ConvexHull(pts)
        keep = np.asarray(ch.vertices)
        remap = -np.ones(len(pts), dtype=int)
        remap[keep] = np.arange(len(keep))
        self.vertices_B = pts[keep].copy()
        faces = remap[ch.simplices]
        normals = ch.equations[:, :3].copy()
        offsets = -ch.equations[:, 3].copy()
        V = self.vertices_B
        a, b, c = V[faces[:, 0]], V[faces[:, 1]], V[faces[:, 2]]
        cr = np.cross(b - a, c - a)
        flip = np.einsum("ij,ij->i", cr, normals) < 0
        faces[flip] = faces[flip][:, [0, 2, 1]]
        self.faces = faces
        self.normals = normals
        self.offsets = offsets
        self.areas = 0.5 * np.linalg.norm(cr, axis=1)
        self.centroid = V.mean(0)
        self._o_off = self.offsets - self.normals @ self.centroid  # > 0: centroid inside

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def contains(self, p, tol: float = 1e-9) -> np.ndarray:
        """Whether points ``p`` (..., 3) lie inside or on the hull."""
        p = np.asarray(p, dtype=float)
        return np.all(p @ self.normals.T <= self.offsets + tol, axis=-1)

    def distance_outside(self, p) -> np.ndarray:
        """Largest plane violation ``max(n·p - b)`` (m): < 0 inside, 0 on the surface, > 0 outside."""
        p = np.asarray(p, dtype=float)
        return np.max(p @ self.normals.T - self.offsets, axis=-1)

    def project(self, p) -> tuple[np.ndarray, np.ndarray]:
        """Radial projection onto the surface from :attr:`centroid`.

        Parameters
        ----------
        p : (..., 3) points (any, not the centroid itself)

        Returns
        -------
        surface points (..., 3), index of the face hit (...)
        """
        p = np.asarray(p, dtype=float)
        d = p - self.centroid
        nd = d @ self.normals.T  # (..., F)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(nd > 1e-15, self._o_off / nd, np.inf)
        f = np.argmin(t, axis=-1)
        tt = np.take_along_axis(t, f[..., None], -1)
        tt = np.where(np.isfinite(tt), tt, 0.0)
        return self.centroid + tt * d, f

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` points uniform over the surface (area-weighted faces, uniform barycentric)."""
        f = rng.choice(self.n_faces, size=n, p=self.areas / self.areas.sum())
        u, v = rng.random(n), rng.random(n)
        s = u + v > 1
        u, v = np.where(s, 1 - u, u), np.where(s, 1 - v, v)
        V = self.vertices_B[self.faces[f]]
        pts = V[:, 0] + u[:, None] * (V[:, 1] - V[:, 0]) + v[:, None] * (V[:, 2] - V[:, 0])
        return pts, f

    def line_intersection(self, c0, u) -> tuple[float, float] | None:
        """Parameters ``(λ_in, λ_out)`` where the line ``c0 + λ u`` enters and leaves the hull, or None."""
        c0 = np.asarray(c0, dtype=float)
        u = np.asarray(u, dtype=float)
        nu = self.normals @ u
        slack = self.offsets - self.normals @ c0
        par = np.abs(nu) < 1e-14
        if np.any(par & (slack < 0)):
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = slack / nu
        lo = np.max(lam[(nu < 0) & ~par], initial=-np.inf)
        hi = np.min(lam[(nu > 0) & ~par], initial=np.inf)
        if not (lo <= hi and math.isfinite(lo) and math.isfinite(hi)):
            return None
        return float(lo), float(hi)

    def to_dict(self) -> dict:
        """Vertices and faces as lists (JSON-ready)."""
        return {"vertices_B": self.vertices_B.tolist(), "faces": self.faces.tolist()}


def vehicle_hull(params_or_geometry, guards: bool = False) -> Hull:
    """Convex hull (body FRD) of a vehicle's collision shape (:class:`VehicleGeometry`)."""
    g = params_or_geometry
    if isinstance(g, VehicleParams):
        g = VehicleGeometry.from_params(g, guards=guards)
    return Hull(g.hull_points())


def line_of_action(f_B, m_B) -> tuple[np.ndarray, np.ndarray]:
    """Point of the line of action closest to the CoM, ``(f × m)/‖f‖²``, and the unit direction ``f/‖f‖``.

    Shapes (..., 3) -> (..., 3), (..., 3). ``f`` must be non-zero.
    """
    f = np.asarray(f_B, dtype=float)
    m = np.asarray(m_B, dtype=float)
    n2 = np.sum(f * f, axis=-1, keepdims=True)
    return np.cross(f, m) / n2, f / np.sqrt(n2)


def candidate_points(hull: Hull, f_B, m_B):
    """Where the line of action crosses the hull: ``(entry, exit)`` points (3,), or None if it misses.

    The entry point (travelling along ``+f``) is the one a pushing contact can be at.
    """
    c0, u = line_of_action(f_B, m_B)
    lam = hull.line_intersection(c0, u)
    if lam is None:
        return None
    return c0 + lam[0] * u, c0 + lam[1] * u


# --------------------------------------------------------------------------- particle filter


@dataclass
class ContactParticleFilter:
    """Particle filter over the hull surface for the contact point (body FRD, m).

    Each particle is a surface point ``c``. On every sample of the estimated
    contact wrench ``(f̂_B, m̂_B)`` its log-weight gains

    - ``β·[-½‖r⊥‖²/σ² - log σ²]`` with ``r⊥`` the part of ``m̂ - c × f̂``
      normal to ``f̂`` (the part along ``f̂`` is the same for every ``c``) and
      ``σ² = σ_m² + σ_f²‖c‖²`` (torque noise plus force noise through the
      lever arm); ``β`` < 1 tempers the samples, which are correlated in
      time (the estimator is a low-pass filter);
    - a friction-cone term ``-½ (max(0, θ - atan μ)/σ_θ)²``, ``θ`` the angle
      between ``f̂`` and the inward normal at ``c``: the other crossing of
      the line of action, where the force would pull, is ruled out.

    After each update: systematic resampling when the effective sample size
    drops below half, a small random walk of every particle (the contact may
    slide) projected back onto the surface, and a few particles re-seeded
    around the line-of-action entry point (:func:`candidate_points`) so a new
    or moved contact is found quickly. The estimate is the weighted mean
    projected onto the surface, its uncertainty the weighted covariance.

    Parameters
    ----------
    hull : Hull
    n_particles : int
    sigma_f : float
        Force noise of the wrench estimate (N, per axis).
    sigma_m : float
        Torque noise of the wrench estimate (N·m, per axis).
    mu : float
        Largest friction coefficient expected (cone half angle ``atan μ``).
    sigma_theta : float
        Softness of the cone (rad).
    temper : float
        ``β`` in (0, 1].
    walk : float
        Random-walk step per update (m).
    reseed_fraction : float
        Share of particles re-seeded around the entry point per update.
    reseed_sigma : float
        Spread of re-seeded particles (m).
    min_force : float
        Samples with ``‖f̂‖`` below this (N) carry no direction and are ignored.
    seed : int
    """

    hull: Hull
    n_particles: int = 256
    sigma_f: float = 0.03
    sigma_m: float = 0.006
    mu: float = 1.0
    sigma_theta: float = 0.15
    temper: float = 0.3
    walk: float = 0.002
    reseed_fraction: float = 0.05
    reseed_sigma: float = 0.01
    min_force: float = 0.15
    seed: int = 0
    particles: np.ndarray = field(init=False, repr=False)
    logw: np.ndarray = field(init=False, repr=False)
    face: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if self.n_particles < 16:
            raise ParameterError("ContactParticleFilter.n_particles",
                                 f"must be >= 16, got {self.n_particles}")
        for name in ("sigma_f", "sigma_m", "mu", "sigma_theta", "temper", "min_force"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"ContactParticleFilter.{name}", f"must be > 0, got {v!r}")
        if self.temper > 1:
            raise ParameterError("ContactParticleFilter.temper", f"must be <= 1, got {self.temper}")
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the contact: particles uniform over the surface at the next update."""
        self.rng = np.random.default_rng(self.seed)
        self.particles = np.zeros((self.n_particles, 3))
        self.face = np.zeros(self.n_particles, dtype=int)
        self.logw = np.zeros(self.n_particles)
        self.initialised = False
        self.n_updates = 0
        self._estimate = None

    @property
    def weights(self) -> np.ndarray:
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    @property
    def estimate(self) -> np.ndarray | None:
        """Current contact point estimate (3,), m body FRD; None before the first informative sample."""
        return None if self._estimate is None else self._estimate.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Weighted particle covariance (3, 3), m²."""
        w = self.weights
        d = self.particles - w @ self.particles
        return (w[:, None] * d).T @ d

    @property
    def std(self) -> np.ndarray:
        """Per-axis standard deviation of the particle cloud (3,), m."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    # ------------------------------------------------------------------ update
    def _reseed(self, idx, centre):
        p = centre + self.reseed_sigma * self.rng.standard_normal((len(idx), 3))
        self.particles[idx], self.face[idx] = self.hull.project(p)

    def update(self, f_B, m_B) -> np.ndarray | None:
        """Feed one wrench sample (N, N·m, body FRD); returns the estimate (3,) or None.

        A sample with ``‖f̂‖ < min_force`` leaves the filter unchanged.
        """
        f = np.asarray(f_B, dtype=float)
        m = np.asarray(m_B, dtype=float)
        fn = float(np.linalg.norm(f))
        if not (math.isfinite(fn) and fn >= self.min_force and np.all(np.isfinite(m))):
            return self.estimate
        u = f / fn
        cand = candidate_points(self.hull, f, m)
        N = self.n_particles
        if not self.initialised:
            self.particles, self.face = self.hull.sample_surface(N, self.rng)
            if cand is not None:
                k = N // 2
                self._reseed(np.arange(k), cand[0])
            self.logw[:] = 0.0
            self.initialised = True
        c = self.particles
        r = m - np.cross(c, f)
        r = r - (r @ u)[:, None] * u
        s2 = self.sigma_m**2 + self.sigma_f**2 * np.sum(c * c, axis=1)
        ll = -0.5 * np.sum(r * r, axis=1) / s2 - np.log(s2)
        cos_t = np.clip(-(self.hull.normals[self.face] @ u), -1.0, 1.0)
        excess = np.maximum(np.arccos(cos_t) - math.atan(self.mu), 0.0)
        ll = self.temper * ll - 0.5 * (excess / self.sigma_theta) ** 2
        self.logw = self.logw + ll
        self.logw -= self.logw.max()
        w = self.weights
        est = w @ c
        self._estimate = self.hull.project(est)[0] if np.linalg.norm(est - self.hull.centroid) > 0 else est
        self.n_updates += 1
        # resample, move, re-seed
        ess = 1.0 / np.sum(w * w)
        if ess < 0.5 * N:
            pos = (self.rng.random() + np.arange(N)) / N
            idx = np.minimum(np.searchsorted(np.cumsum(w), pos), N - 1)
            self.particles = self.particles[idx]
            self.face = self.face[idx]
            self.logw = np.zeros(N)
            moved = self.particles + self.walk * self.rng.standard_normal((N, 3))
            self.particles, self.face = self.hull.project(moved)
        if cand is not None and self.reseed_fraction > 0:
            k = max(1, int(round(self.reseed_fraction * N)))
            worst = np.argpartition(self.logw, k)[:k]
            self._reseed(worst, cand[0])
            self.logw[worst] = np.median(self.logw)
        return self.estimate


class ContactLocaliser:
    """The particle filter run by the harness, gated by a contact detector.

    While the detector flags a contact, every sample updates the filter; once
    no contact has been flagged for ``reset_after`` seconds the filter
    forgets the contact, so the next one starts from a uniform cloud.

    Parameters
    ----------
    hull : Hull
    reset_after : float, s
    **pf : keyword arguments of :class:`ContactParticleFilter`
    """

    def __init__(self, hull: Hull, reset_after: float = 0.2, **pf):
        self.hull = hull
        self.filter = ContactParticleFilter(hull, **pf)
        self.reset_after = float(reset_after)
        self._quiet = math.inf

    def reset(self) -> None:
        self.filter.reset()
        self._quiet = math.inf

    def step(self, f_B, m_B, contact: bool, dt: float):
        """One sample: estimated wrench (N, N·m, body FRD), detector flag, sample period (s).

        Returns ``(estimate (3,), std (3,))`` in m, NaN while no contact is flagged
        or before the first informative sample.
        """
        nan = np.full(3, np.nan)
        if not contact:
            self._quiet += dt
            # (to rounding: a log's steps sum to reset_after only within a few ulps)
            if self._quiet >= self.reset_after - 1e-9 and self.filter.initialised:
                self.filter.reset()
            return nan, nan
        self._quiet = 0.0
        est = self.filter.update(f_B, m_B)
        if est is None:
            return nan, nan
        return est, self.filter.std


def disturbance_contact_point(F_W, F_B, P_B, mask) -> np.ndarray | None:
    """Point of the active contact disturbances (force-magnitude-weighted mean of their ``P_B``), or None.

    ``F_W``, ``F_B`` (D, 3) N, ``P_B`` (D, 3) m, ``mask`` (D,) bool: which are contacts.
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return None
    w = np.linalg.norm(np.asarray(F_W)[mask] + np.asarray(F_B)[mask], axis=1)
    if w.sum() <= 0:
        return None
    return (w[:, None] * np.asarray(P_B)[mask]).sum(0) / w.sum()


# --------------------------------------------------------------------------- metrics


def localisation_metrics(log, tol: float = 0.03, converge_s: float = 0.5) -> dict:
    """Contact-location metrics of a run log with localisation columns (SPEC §8).

    Per contact episode (``true_contact`` rising to falling edge, with a true
    contact point logged): the error ``‖ĉ - c‖`` (m) on every sample that has
    both; ``convergence_s``: the time from onset until the error stays at or
    below ``tol`` for the rest of the episode (inf if never). The median and
    90th percentile are over samples later than ``converge_s`` after an onset.

    Returns a flat dict: ``contact_location_median_err_m``,
    ``contact_location_p90_err_m``, ``contact_location_convergence_s`` (the
    worst episode) and ``contact_location_convergence_per_contact_s``.
    """
    from ..sim.metrics import edges

    t = log["t"].to_numpy()
    if "est_contact_point_B_x" not in log or "true_contact_point_B_x" not in log:
        return {}
    est = log[[f"est_contact_point_B_{c}" for c in "xyz"]].to_numpy()
    tru = log[[f"true_contact_point_B_{c}" for c in "xyz"]].to_numpy()
    err = np.linalg.norm(est - tru, axis=1)
    contact = log["true_contact"].to_numpy().astype(bool) & np.all(np.isfinite(tru), axis=1)
    r, f = edges(contact)
    conv, late = [], np.zeros(len(t), dtype=bool)
    for a, b in zip(r, f, strict=True):
        if t[b - 1] - t[a] < converge_s:
            continue  # too short to judge (a graze)
        e = err[a:b]
        bad = np.flatnonzero(~(e <= tol))
        conv.append(0.0 if bad.size == 0 else (math.inf if bad[-1] == len(e) - 1
                                               else float(t[a + bad[-1] + 1] - t[a])))
        late[a:b] |= t[a:b] >= t[a] + converge_s
    ok = late & np.isfinite(err)
    return {
        "contact_location_median_err_m": float(np.median(err[ok])) if ok.any() else math.nan,
        "contact_location_p90_err_m": float(np.percentile(err[ok], 90)) if ok.any() else math.nan,
        "contact_location_convergence_s": max(conv) if conv else math.nan,
        "contact_location_convergence_per_contact_s": conv,
    }
