"""Vehicle identification from a flight log, and TOML vehicle files.

Conventions (SPEC §1): SI units, world NED, body FRD, thrust along -z_B,
rotor thrust ``T_i = k_f·omega_i²`` (SPEC §2). ``omega`` is in the log's
units (``log.meta["omega_units"]``: rad/s from ESC telemetry, or the
normalised equivalent speed of :mod:`aerowrench.io.ulog` for command-only
logs); every identified coefficient is in those units.

Thrust model
------------
The accelerometer measures the specific force. Along ``z_B`` the rotors
produce ``-(Σ T_i)/m`` and, near hover, aerodynamic forces along ``z_B`` are
small, so

    a_B,z = -c · Σ omega_i²,   c = k_f / m

is fitted by least squares (no intercept) on **hover segments**: samples
that are airborne (PX4's ``px4_landed`` series is 0 where it exists, and the
collective ``Σ omega²`` is above half its airborne median, which excludes
spool-up and touchdown while the vehicle still sits on the ground), whose
velocity is small (``|v_W| < v_max``) and whose specific force, averaged over
``bin_s``, is close to hover (``|a_B + g·e3| < acc_dev_max``). The samples
are grouped into ``bin_s`` bins; bins whose ratio ``-a_z/Σ omega²`` is an
outlier (more than 4 scaled MADs, or 1 %, from the median) are rejected -
this catches ground contact that PX4's land detector has not flagged yet -
and ``c`` is the least-squares fit over the samples of the remaining bins.

The implied equal-rotor hover speed is ``omega_h = sqrt(g / (n·c))``; for
normalised command units ``omega_h²`` is the relative hover thrust, which is
what PX4's ``hover_thrust_estimate`` estimates: both are reported, with their
difference.

Drag
----
Rotor drag (SPEC §5) ``f_drag_B = -(Σ omega_i)·A_d·v_r_B`` is fitted per
horizontal axis from forward-flight samples (airborne, horizontal body-frame
speed ``> v_fwd_min``, default 1 m/s, at least ``min_fwd_time`` of them),
assuming still air (``v_r = v``): ``a_B,x = -(d_x/m)·(Σ omega)·v_B,x``.
Without such segments the drag is reported as not identifiable.
:class:`VehicleParams` has no drag field, so the coefficients are reported
in the result and written to the vehicle file's ``[identification]`` table.

Mass
----
A log alone cannot separate ``k_f`` from ``m``. With a known mass (the
``mass`` argument, or a ``vehicle`` whose name does not contain
``"mass-normalised"``) the
identified vehicle keeps it and ``k_f = c·m``. With an unknown mass (a
mass-normalised vehicle, e.g. from :func:`aerowrench.io.vehicle_from_px4_params`
without ``mass``) the identified vehicle has **mass 1.0 and k_f = c**: forces
estimated with it are per unit mass (N/kg = m/s²), and its inertia is per
unit mass; its name contains ``"mass-normalised"`` and the result says so.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError, ParameterError
from ..vehicle import VehicleParams
from .tabular import MeasurementLog, atomic_write_bytes
from .ulog import MASS_NORMALISED_TAG

__all__ = [
    "IdentificationResult",
    "find_hover_segments",
    "identify",
    "write_vehicle_file",
    "read_vehicle_file",
]


def _moving_mean(x: np.ndarray, k: int) -> np.ndarray:
    """Centred moving average over ``k`` samples along axis 0 (shrinking at the ends)."""
    if k <= 1:
        return x.astype(float)
    x = np.asarray(x, dtype=float)
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    n = len(x)
    lo = np.clip(np.arange(n) - k // 2, 0, n)
    hi = np.clip(np.arange(n) - k // 2 + k, 0, n)
    cnt = (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return (c[hi] - c[lo]) / cnt


def _segments(mask: np.ndarray, t: np.ndarray, min_duration: float) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of runs of True lasting at least ``min_duration`` s."""
    out = []
    m = np.concatenate([[False], mask, [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    for a, b in zip(starts, ends, strict=True):
        if t[b - 1] - t[a] >= min_duration:
            out.append((int(a), int(b)))
    return out


def _airborne(log: MeasurementLog) -> tuple[np.ndarray, str]:
    s2 = np.sum(np.square(log.omega), axis=1)
    if "px4_landed" in log.series:
        land = np.asarray(log.series["px4_landed"], dtype=float)
        air = np.isfinite(land) & (land < 0.5)
        how = "px4_landed == 0"
    else:
        air = np.ones(len(log), dtype=bool)
        how = "no landed series"
    if air.any():
        floor = 0.5 * float(np.median(s2[air]))
        air &= s2 > floor
        how += f" and Σomega² > {floor:.4g} (half the airborne median)"
    return air, how


def find_hover_segments(
    log: MeasurementLog,
    *,
    v_max: float = 1.0,
    acc_dev_max: float = 1.0,
    bin_s: float = 0.25,
    min_duration: float = 0.5,
) -> tuple[np.ndarray, list[tuple[float, float]], dict]:
    """Samples of near-hover flight (see the module docstring for the criteria).

    Returns
    -------
    mask : array of bool (N,)
    segments : list of (t_start, t_end) in s
    counts : dict
        How many samples pass each criterion (for error messages and reports).
    """
    if log.omega is None:
        raise LogError("the log has no rotor speeds: nothing to identify")
    if len(log) < 3:
        raise LogError("the log has fewer than 3 samples")
    dt = float(np.median(np.diff(log.t)))
    k = max(1, int(round(bin_s / dt)))
    g = 9.81
    air, how = _airborne(log)
    acc_s = _moving_mean(log.acc_B, k)
    dev = np.linalg.norm(acc_s + np.array([0.0, 0.0, g]), axis=1)
    still_acc = dev < acc_dev_max
    speed = np.linalg.norm(log.v_W, axis=1)
    slow = np.where(np.isfinite(speed), speed < v_max, True)
    mask = air & still_acc & slow
    segs = _segments(mask, log.t, min_duration)
    final = np.zeros(len(log), dtype=bool)
    for a, b in segs:
        final[a:b] = True
    counts = {
        "samples": len(log),
        "airborne": int(air.sum()),
        "airborne_rule": how,
        f"|v_W| < {v_max:g} m/s": int(slow.sum()),
        f"|a_B + g e3| < {acc_dev_max:g} m/s² ({bin_s:g} s mean)": int(still_acc.sum()),
        "all criteria": int(mask.sum()),
        f"in segments >= {min_duration:g} s": int(final.sum()),
    }
    return final, [(float(log.t[a]), float(log.t[b - 1])) for a, b in segs], counts


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found. Units: SI; ``omega`` in ``omega_units``.

    Attributes
    ----------
    vehicle : VehicleParams
        The identified vehicle (mass 1.0 and ``k_f = c`` when mass-normalised).
    mass_normalised : bool
        True when the mass is unknown: forces from ``vehicle`` are per unit mass.
    c, c_std : float
        ``k_f / m`` (m/s² per omega-unit²) and its standard error.
    k_f : float
        Identified thrust coefficient (N per omega-unit², or N/kg when mass-normalised).
    omega_units : str
        ``"rad/s"`` or ``"normalised"``.
    hover_omega : float
        Equal-rotor hover speed ``sqrt(g/(n·c))``.
    hover_thrust : float or None
        Relative hover thrust ``hover_omega²`` (normalised units only).
    hover_thrust_px4, hover_thrust_diff : float or None
        Median of PX4's valid ``hover_thrust_estimate`` and ``hover_thrust - hover_thrust_px4``.
    hover_samples, hover_time : int, float
        Samples (and seconds) used in the fit.
    hover_segments : tuple of (t_start, t_end)
    bins_used, bins_rejected : int
    residual_rms : float
        RMS of ``a_B,z + c·Σomega²`` over the samples used (m/s²).
    drag : dict or None
        ``d_x``, ``d_y`` (per unit mass when mass-normalised: (m/s²)/(omega-unit·m/s)),
        their standard errors, ``samples``, ``time``; None when not identifiable.
    drag_status : str
    criteria : dict
        Thresholds and per-criterion sample counts.
    notes : tuple of str
    """

    vehicle: VehicleParams
    mass_normalised: bool
    c: float
    c_std: float
    k_f: float
    omega_units: str
    hover_omega: float
    hover_thrust: float | None
    hover_thrust_px4: float | None
    hover_thrust_diff: float | None
    hover_samples: int
    hover_time: float
    hover_segments: tuple[tuple[float, float], ...]
    bins_used: int
    bins_rejected: int
    residual_rms: float
    drag: dict | None
    drag_status: str
    criteria: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """Plain dict (TOML/JSON friendly; None values dropped; vehicle excluded)."""
        d = {
            "mass_normalised": self.mass_normalised,
            "c": self.c,
            "c_std": self.c_std,
            "k_f": self.k_f,
            "omega_units": self.omega_units,
            "hover_omega": self.hover_omega,
            "hover_thrust": self.hover_thrust,
            "hover_thrust_px4": self.hover_thrust_px4,
            "hover_thrust_diff": self.hover_thrust_diff,
            "hover_samples": self.hover_samples,
            "hover_time": self.hover_time,
            "hover_segments": [list(s) for s in self.hover_segments],
            "bins_used": self.bins_used,
            "bins_rejected": self.bins_rejected,
            "residual_rms": self.residual_rms,
            "drag_status": self.drag_status,
            "drag": self.drag,
            "notes": list(self.notes),
        }
        return {k: v for k, v in d.items() if v is not None}

    def summary(self) -> str:
        """A few human-readable lines."""
        u = "omega-unit" if self.omega_units == "normalised" else "(rad/s)"
        lines = [
            f"thrust model: c = k_f/m = {self.c:.5g} ± {self.c_std:.2g} m/s² per {u}² "
            f"from {self.hover_samples} samples ({self.hover_time:.2f} s) in "
            f"{len(self.hover_segments)} hover segment(s); residual RMS "
            f"{self.residual_rms:.3g} m/s²",
            f"hover: omega_h = {self.hover_omega:.4g} ({self.omega_units})",
        ]
        if self.hover_thrust is not None:
            s = f"relative hover thrust {self.hover_thrust:.4f}"
            if self.hover_thrust_px4 is not None:
                s += (f"; PX4 hover_thrust_estimate {self.hover_thrust_px4:.4f} "
                      f"(difference {self.hover_thrust_diff:+.4f}, "
                      f"{100 * self.hover_thrust_diff / self.hover_thrust_px4:+.2f} %)")
            lines.append(s)
        lines.append(f"drag: {self.drag_status}")
        if self.mass_normalised:
            lines.append("mass unknown: vehicle is mass-normalised (mass 1, k_f = c); "
                         "forces are per unit mass (N/kg)")
        return "\n".join(lines)


def _is_mass_normalised(vehicle: VehicleParams) -> bool:
    return MASS_NORMALISED_TAG in vehicle.name


def identify(
    log: MeasurementLog,
    vehicle: VehicleParams,
    *,
    mass: float | None = None,
    v_max: float = 1.0,
    acc_dev_max: float = 1.0,
    bin_s: float = 0.25,
    min_duration: float = 0.5,
    v_fwd_min: float = 1.0,
    min_fwd_time: float = 2.0,
) -> IdentificationResult:
    """Identify the thrust (and, where possible, drag) model from a log.

    Parameters
    ----------
    log : MeasurementLog
    vehicle : VehicleParams
        Geometry, spins, ``k_m/k_f`` ratio, speed limits and inertia are kept;
        ``k_f`` is replaced. Its rotor count must match the log.
    mass : float, optional
        Known mass (kg). Otherwise the vehicle's mass is used, unless the
        vehicle is mass-normalised (its name contains ``"mass-normalised"``):
        then mass 1.0.
    v_max, acc_dev_max, bin_s, min_duration : float
        Hover criteria (m/s, m/s², s, s); see the module docstring.
    v_fwd_min, min_fwd_time : float
        Forward-flight criteria for the drag fit (m/s, s).

    Raises
    ------
    LogError
        No hover segment (the message gives the sample count that passed each
        criterion), or an identified thrust that cannot lift the vehicle at
        its ``omega_max`` (log and vehicle speed units disagree).
    """
    if log.omega is None:
        raise LogError("the log has no rotor speeds: nothing to identify")
    n = log.n_rotors
    if vehicle.n_rotors != n:
        raise LogError(f"the log has {n} rotors, vehicle {vehicle.name!r} has {vehicle.n_rotors}")
    g = vehicle.g
    mask, segs, counts = find_hover_segments(log, v_max=v_max, acc_dev_max=acc_dev_max,
                                             bin_s=bin_s, min_duration=min_duration)
    criteria = {"v_max": v_max, "acc_dev_max": acc_dev_max, "bin_s": bin_s,
                "min_duration": min_duration, "counts": counts}
    if not mask.any():
        raise LogError(
            "no hover segment found: "
            + ", ".join(f"{k}: {v}" for k, v in counts.items())
            + " (relax v_max / acc_dev_max?)"
        )
    dt = float(np.median(np.diff(log.t)))
    kb = max(1, int(round(bin_s / dt)))
    az = log.acc_B[:, 2]
    s2 = np.sum(np.square(log.omega), axis=1)
    bins = []
    for a, b in _segments(mask, log.t, min_duration):
        starts = list(range(a, b, kb))
        for s in starts:
            if min(s + kb, b) - s >= max(1, kb // 2):  # drop a short remainder
                bins.append((s, min(s + kb, b)))
    if not bins:
        raise LogError("hover segments are shorter than one bin")
    bz = np.array([az[a:b].mean() for a, b in bins])
    bs = np.array([s2[a:b].mean() for a, b in bins])
    ratio = -bz / bs
    med = float(np.median(ratio))
    mad = 1.4826 * float(np.median(np.abs(ratio - med)))
    tol = max(4.0 * mad, 0.01 * abs(med))
    good = np.abs(ratio - med) <= tol
    if good.sum() < 2:
        raise LogError(f"hover fit: only {int(good.sum())} consistent bin(s) of {len(bins)}")
    sel = np.zeros(len(log), dtype=bool)
    for (a, b), ok in zip(bins, good, strict=True):
        if ok:
            sel[a:b] = True
    c = float(np.dot(-az[sel], s2[sel]) / np.dot(s2[sel], s2[sel]))
    res = az[sel] + c * s2[sel]
    residual_rms = float(np.sqrt(np.mean(res**2)))
    rb = -bz[good] - c * bs[good]
    nb = int(good.sum())
    c_std = float(np.sqrt(np.sum(rb**2) / max(nb - 1, 1)) / math.sqrt(np.dot(bs[good], bs[good])))
    if not (math.isfinite(c) and c > 0):
        raise LogError(f"hover fit gave a non-positive thrust coefficient c = {c!r}")
    units = str(log.meta.get("omega_units", "rad/s"))
    hover_omega = math.sqrt(g / (n * c))
    hover_thrust = hover_omega**2 if units == "normalised" else None
    h_px4 = None
    if "px4_hover_thrust" in log.series:
        h = np.asarray(log.series["px4_hover_thrust"], dtype=float)
        v = np.asarray(log.series.get("px4_hover_thrust_valid", np.ones(len(log))), dtype=float)
        ok = np.isfinite(h) & (v > 0.5)
        if ok.any():
            h_px4 = float(np.median(h[ok]))
    diff = (hover_thrust - h_px4) if (hover_thrust is not None and h_px4 is not None) else None

    # mass and the identified vehicle ----------------------------------------
    veh_norm = _is_mass_normalised(vehicle)
    if mass is not None:
        m = float(mass)
        if not (math.isfinite(m) and m > 0):
            raise ParameterError("mass", f"must be a finite value > 0, got {mass!r}")
        m_norm = False
    elif veh_norm:
        m, m_norm = 1.0, True
    else:
        m, m_norm = vehicle.mass, False
    J = vehicle.J
    if m_norm and not veh_norm:
        J = J / vehicle.mass
    elif not m_norm and veh_norm:
        J = J * m
    k_f = c * m
    k_m = vehicle.k_m / vehicle.k_f * k_f
    if n * c * vehicle.omega_max**2 <= g:
        raise LogError(
            f"identified c = {c:.4g} gives a maximum thrust of {n * c * vehicle.omega_max**2:.3g} "
            f"m/s² per unit mass at omega_max = {vehicle.omega_max:g}, below g: the log's rotor "
            f"speeds ({units}) and vehicle {vehicle.name!r} use different units"
        )
    base = vehicle.name.replace(f"-{MASS_NORMALISED_TAG}", "").replace("-identified", "")
    name = f"{base}-identified" + (f"-{MASS_NORMALISED_TAG}" if m_norm else "")
    src_file = log.meta.get("source", "<log>")
    source = (f"identified from {src_file}: c = k_f/m = {c:.6g} ± {c_std:.2g} from "
              f"{int(sel.sum())} hover samples; "
              + ("MASS-NORMALISED: mass = 1, k_f = c, forces per unit mass (N/kg); "
                 if m_norm else f"mass {m:g} kg; ")
              + f"geometry, spins, k_m/k_f, limits from {vehicle.name!r}")
    new = VehicleParams(
        name=name, mass=m, inertia=tuple(tuple(float(x) for x in r) for r in J),
        rotor_positions=vehicle.rotor_positions, rotor_spin=vehicle.rotor_spin, k_f=k_f,
        k_m=k_m, rotor_radius=vehicle.rotor_radius, omega_min=vehicle.omega_min,
        omega_max=vehicle.omega_max, tau_motor_up=vehicle.tau_motor_up,
        tau_motor_down=vehicle.tau_motor_down, g=g, source=source,
    )

    # drag ----------------------------------------------------------------------
    drag, drag_status = _fit_drag(log, m, v_fwd_min, min_fwd_time)
    notes = []
    if m_norm:
        notes.append("mass unknown: the identified vehicle has mass 1.0 and k_f = c, so "
                     "estimated forces are per unit mass (N/kg = m/s²)")
    if int((~good).sum()):
        notes.append(f"{int((~good).sum())} of {len(bins)} hover bins rejected as outliers "
                     "(e.g. ground contact not yet flagged by the land detector)")
    if units == "normalised":
        notes.append("omega is the normalised equivalent speed sqrt(T_i/mean(CT)); "
                     "omega² is PX4's relative thrust")
    return IdentificationResult(
        vehicle=new, mass_normalised=m_norm, c=c, c_std=c_std, k_f=k_f, omega_units=units,
        hover_omega=hover_omega, hover_thrust=hover_thrust, hover_thrust_px4=h_px4,
        hover_thrust_diff=diff, hover_samples=int(sel.sum()),
        hover_time=float(sel.sum() * dt), hover_segments=tuple(segs), bins_used=nb,
        bins_rejected=int((~good).sum()), residual_rms=residual_rms, drag=drag,
        drag_status=drag_status, criteria=criteria, notes=tuple(notes),
    )


def _fit_drag(log: MeasurementLog, m: float, v_fwd_min: float, min_fwd_time: float):
    from ..rotations import quat_to_rotmat

    if not np.all(np.isfinite(log.v_W)):
        finite = np.all(np.isfinite(log.v_W), axis=1)
    else:
        finite = np.ones(len(log), dtype=bool)
    if not finite.any():
        return None, "not identifiable: the log has no velocity"
    air, _ = _airborne(log)
    R = quat_to_rotmat(log.q_WB)
    v_B = np.einsum("nji,nj->ni", R, np.where(finite[:, None], log.v_W, 0.0))
    vh = np.linalg.norm(v_B[:, :2], axis=1)
    sel = air & finite & (vh > v_fwd_min)
    dt = float(np.median(np.diff(log.t)))
    t_fwd = float(sel.sum() * dt)
    vmax = float(vh[air & finite].max()) if (air & finite).any() else 0.0
    if t_fwd < min_fwd_time:
        return None, (f"not identifiable: {t_fwd:.2f} s of forward flight with horizontal speed "
                      f"> {v_fwd_min:g} m/s (need {min_fwd_time:g} s; the largest airborne "
                      f"horizontal speed is {vmax:.2f} m/s)")
    s1 = np.sum(log.omega[sel], axis=1)
    out = {"samples": int(sel.sum()), "time": t_fwd, "v_fwd_min": v_fwd_min,
           "units": "per unit mass" if m == 1.0 else "N per (omega-unit·m/s)"}
    for j, ax in enumerate("xy"):
        x = s1 * v_B[sel, j]
        y = log.acc_B[sel, j]
        den = float(np.dot(x, x))
        if den <= 0:
            out[f"d_{ax}"] = float("nan")
            out[f"d_{ax}_std"] = float("nan")
            continue
        d_over_m = -float(np.dot(y, x)) / den
        r = y + d_over_m * x
        out[f"d_{ax}"] = d_over_m * m
        out[f"d_{ax}_std"] = m * float(np.sqrt(np.mean(r**2) / den))
    return out, (f"identified from {t_fwd:.2f} s of forward flight: d_x = {out['d_x']:.4g}, "
                 f"d_y = {out['d_y']:.4g}")


# ----------------------------------------------------------------------
# TOML vehicle files


def _toml_str(s: str) -> str:
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 0x20 or o == 0x7F:
            out.append({"\n": "\\n", "\t": "\\t", "\r": "\\r"}.get(ch, f"\\u{o:04X}"))
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(v) -> str:
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    raise ParameterError("vehicle file", f"cannot write a value of type {type(v).__name__}")


def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "-_" for c in k) else _toml_str(k)


def _toml_table(d: dict, prefix: str) -> list[str]:
    lines, sub = [], []
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            sub.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in sub:
        name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
        lines += ["", f"[{name}]"] + _toml_table(v, name)
    return lines


def write_vehicle_file(vehicle: VehicleParams, path, identification=None) -> Path:
    """Write ``vehicle`` as a TOML file (atomic: temporary file, then ``os.replace``).

    The vehicle's fields (:meth:`VehicleParams.to_dict`, SI units, body FRD)
    are top-level keys; ``identification`` (an :class:`IdentificationResult`
    or a dict) goes to an ``[identification]`` table that
    :func:`read_vehicle_file` returns separately.
    """
    path = Path(path)
    if isinstance(identification, IdentificationResult):
        identification = identification.to_dict()
    lines = [
        "# aerowrench vehicle file (TOML). SI units; body frame FRD (x forward, y right, z down),",
        "# rotor thrust T_i = k_f*omega_i^2 along -z_B; rotor_spin +1 = counter-clockwise seen",
        "# from above (reaction torque about +z_B).",
    ]
    if MASS_NORMALISED_TAG in vehicle.name:
        lines.append("# MASS-NORMALISED: mass = 1, forces and torques per unit mass (N/kg).")
    lines += _toml_table(vehicle.to_dict(), "")
    if identification:
        lines += ["", "[identification]"] + _toml_table(dict(identification), "identification")
    text = "\n".join(lines) + "\n"
    # check that what we wrote reads back as the same vehicle before replacing the file
    back = VehicleParams.from_dict({k: v for k, v in tomllib.loads(text).items()
                                    if k != "identification"})
    if back != vehicle:
        raise ParameterError("vehicle file", "internal error: TOML round trip mismatch")

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)

    atomic_write_bytes(path, write)
    return path


def read_vehicle_file(path, *, with_identification: bool = False):
    """Read a TOML vehicle file written by :func:`write_vehicle_file` (or by hand).

    Vehicle fields may be top-level keys or a ``[vehicle]`` table.

    Returns
    -------
    VehicleParams, or (VehicleParams, dict) with ``with_identification=True``.

    Raises
    ------
    ParameterError
        Unreadable file, invalid TOML, or invalid/unknown vehicle fields (named).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            d = tomllib.load(fh)
    except OSError as e:
        raise ParameterError(str(path), f"cannot read vehicle file: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(str(path), f"invalid TOML: {e}") from e
    ident = d.pop("identification", {})
    if "vehicle" in d and isinstance(d["vehicle"], dict):
        d = d["vehicle"]
    vehicle = VehicleParams.from_dict(d)
    return (vehicle, ident) if with_identification else vehicle
