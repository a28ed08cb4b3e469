"""RotorPy vehicles as an independent plant: fly them with wind and pushes, log them in our schema.

`RotorPy <https://github.com/spencerfolk/rotorpy>`_ (``pip install aerowrench[rotorpy]``) has its
own multirotor dynamics, aerodynamics and conventions, none of them shared with the built-in plant:

- world frame z-up (x, y, z = east, north, up: ENU), body frame x forward, y left, z up (FLU),
  thrust along ``+z_B``, gravity ``(0, 0, -9.81)``;
- quaternions scalar-last ``(x, y, z, w)`` (SciPy's order), body to world;
- aerodynamics: rotor drag ``H_i = -ϖ_i diag(k_d, k_d, k_z) v_hub``, parasitic drag
  ``-|v| diag(c_Dx, c_Dy, c_Dz) v`` (body axes), translational lift ``k_h (v_x² + v_y²)`` per
  rotor, first-order motors (``tau_m``).

:func:`fly` flies one of its parameter sets (``hummingbird``, ``crazyflie``) under its own SE(3)
controller with a constant wind and external pushes (a force at the centre of mass, added to its
equations of motion) and returns a log whose ``meas_*`` columns are in RotorPy's conventions;
:func:`write_log` writes it with the convention **declared** (CSV first line
``# aerowrench: frame=enu-flu quat=wxyz``, Parquet metadata ``aerowrench.frame`` /
``aerowrench.quat_order``) so that :func:`aerowrench.io.tabular.read_table` converts it to NED/FRD
at the boundary. RotorPy's scalar-last quaternion goes into the named columns
``meas_q_WB_{w,x,y,z}`` (each column holds the component its name says), so the declared
component order is ``wxyz``. The ``true_*`` columns (truth, kept by the reader as comparison
series) are in the same declared frame: world vectors ENU.

:func:`vehicle_from_rotorpy` gives the same vehicle as a :class:`~aerowrench.vehicle.VehicleParams`
(body FRD, spins about ``+z_B`` down), the geometry identification needs.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..errors import ParameterError
from ..vehicle import VehicleParams

__all__ = ["ROTORPY_VEHICLES", "Push", "rotorpy_params", "vehicle_from_rotorpy", "fly", "write_log",
           "enu_to_ned", "FRAME", "QUAT_ORDER"]

#: RotorPy parameter modules by name
ROTORPY_VEHICLES = {"hummingbird": "rotorpy.vehicles.hummingbird_params",
                    "crazyflie": "rotorpy.vehicles.crazyflie_params"}
#: the declared convention of the logs :func:`write_log` writes
FRAME = "enu-flu"
QUAT_ORDER = "wxyz"
#: RotorPy's gravity (m/s²)
G_ROTORPY = 9.81
_FLU_FRD = np.diag([1.0, -1.0, -1.0])
_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _rotorpy():
    try:
        return importlib.import_module("rotorpy")
    except ImportError:
        raise ParameterError("plant", "RotorPy is not installed: pip install 'aerowrench[rotorpy]'") from None


def enu_to_ned(v) -> np.ndarray:
    """World vectors ``(..., 3)`` from ENU to NED (x north, y east, z down)."""
    return np.asarray(v, dtype=float) @ _ENU_NED.T


def rotorpy_params(name: str) -> dict:
    """A RotorPy parameter set (``quad_params`` of its vehicle module), as a copy."""
    _rotorpy()
    if name not in ROTORPY_VEHICLES:
        raise ParameterError("vehicle", f"unknown RotorPy vehicle {name!r}; known: "
                             f"{', '.join(ROTORPY_VEHICLES)}")
    mod = importlib.import_module(ROTORPY_VEHICLES[name])
    return dict(mod.quad_params)


def vehicle_from_rotorpy(params: dict | str, name: str | None = None) -> VehicleParams:
    """The RotorPy vehicle as a :class:`VehicleParams` in body FRD.

    Rotor positions and the inertia tensor are turned from FLU to FRD (``T = diag(1, -1, -1)``:
    ``r_FRD = T r_FLU``, ``J_FRD = T J T``); RotorPy's ``rotor_directions`` (sign of the yaw
    torque about ``+z`` up) become ``rotor_spin`` about ``+z_B`` down (negated). ``k_f = k_eta``,
    ``k_m``, ``tau_m`` both ways, the speed limits and the rotor radius are RotorPy's; ``g`` its 9.81.
    """
    if isinstance(params, str):
        name = name or params
        params = rotorpy_params(params)
    J = np.array([[params["Ixx"], params["Ixy"], params["Ixz"]],
                  [params["Ixy"], params["Iyy"], params["Iyz"]],
                  [params["Ixz"], params["Iyz"], params["Izz"]]], dtype=float)
    J = _FLU_FRD @ J @ _FLU_FRD
    pos = [tuple(float(x) for x in _FLU_FRD @ np.asarray(params["rotor_pos"][k], dtype=float))
           for k in params["rotor_pos"]]
    spin = tuple(int(-s) for s in np.asarray(params["rotor_directions"]))
    return VehicleParams(
        name=f"rotorpy-{name or 'vehicle'}", mass=float(params["mass"]),
        inertia=tuple(tuple(float(x) for x in row) for row in J), rotor_positions=tuple(pos),
        rotor_spin=spin, k_f=float(params["k_eta"]), k_m=float(params["k_m"]),
        rotor_radius=float(params.get("rotor_radius", 0.1)), omega_min=float(params["rotor_speed_min"]),
        omega_max=float(params["rotor_speed_max"]), tau_motor_up=float(params["tau_m"]),
        tau_motor_down=float(params["tau_m"]), g=G_ROTORPY,
        source=f"RotorPy {name} parameters ({ROTORPY_VEHICLES.get(name or '', 'custom')}), FLU -> FRD")


@dataclass(frozen=True)
class Push:
    """An external force at the centre of mass, on over ``[start, end)``.

    Parameters
    ----------
    start, end : float, s
    force_W : 3 floats, N, world **NED** (converted to RotorPy's ENU inside :func:`fly`)
    """

    start: float
    end: float
    force_W: tuple[float, float, float]

    def __post_init__(self):
        if not (math.isfinite(self.start) and math.isfinite(self.end) and 0 <= self.start < self.end):
            raise ParameterError("Push", f"needs 0 <= start < end (s), got {self.start!r}, {self.end!r}")
        f = np.asarray(self.force_W, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ParameterError("Push.force_W", f"must be 3 finite numbers (N), got {self.force_W!r}")


def _pushed_multirotor_class():
    from rotorpy.vehicles.multirotor import Multirotor

    class PushedMultirotor(Multirotor):
        """RotorPy's Multirotor with an external force (world ENU, N) at the CoM."""

        f_ext_W = np.zeros(3)

        def _s_dot_fn(self, t, s, cmd_rotor_speeds):
            s_dot = super()._s_dot_fn(t, s, cmd_rotor_speeds)
            s_dot[3:6] += self.f_ext_W / self.mass
            return s_dot

    return PushedMultirotor


def fly(vehicle: str = "hummingbird", duration: float = 20.0, *, dt: float = 0.01,
        wind_W=(0.0, 0.0, 0.0), pushes=(), trajectory: str = "hover", speed: float = 2.0,
        radius: float = 2.0, altitude: float = 1.0, seed: int = 0, noise: bool = True) -> pd.DataFrame:
    """Fly a RotorPy vehicle under RotorPy's SE(3) controller; a log in RotorPy's conventions.

    Parameters
    ----------
    vehicle : str
        :data:`ROTORPY_VEHICLES` name.
    duration, dt : float, s
        Flight time; control, logging and integration step (RotorPy's ``solve_ivp`` per step).
    wind_W : 3 floats, m/s, world **NED** (constant wind; air velocity)
    pushes : sequence of :class:`Push`
    trajectory : {"hover", "circle"}
        Hover at ``altitude``, or a horizontal circle of ``radius`` (m) flown at ``speed`` (m/s)
        from the start point, its rate ramped up over 3 s (forward flight in calm air excites the
        drag for identification; two speeds separate rotor from body drag).
    seed : int
        Seed of the measurement noise (``noise``): white noise with the ``realistic`` sensor
        preset's figures (accelerometer, gyroscope, rotor speed, position, velocity).

    Returns
    -------
    DataFrame
        ``t``; ``meas_acc_B_*`` (specific force, body FLU), ``meas_gyro_B_*`` (FLU),
        ``meas_omega_0..n-1`` (rad/s), ``meas_p_W_*``, ``meas_v_W_*`` (ENU), ``meas_q_WB_{w,x,y,z}``
        (body FLU to world ENU); truth ``true_f_contact_W_*`` (N, ENU),
        ``true_wind_W_*`` (m/s, ENU), ``true_contact`` (bool), ``true_omega_*``, ``true_v_W_*``,
        ``true_f_ext_W_*`` (N, ENU: everything but the rotors' ``k_eta ϖ²`` thrust and gravity, i.e.
        the push and RotorPy's aerodynamic force: what our estimators estimate).
        ``df.attrs`` holds ``frame`` and ``quat_order``.
    """
    from rotorpy.controllers.quadrotor_control import SE3Control
    from scipy.spatial.transform import Rotation

    from ..sensors import SENSOR_PRESETS

    if not (math.isfinite(duration) and duration > 0 and math.isfinite(dt) and 0 < dt <= 0.05):
        raise ParameterError("fly", f"needs duration > 0 and 0 < dt <= 0.05 s, got {duration!r}, {dt!r}")
    if trajectory not in ("hover", "circle"):
        raise ParameterError("trajectory", f"must be 'hover' or 'circle', got {trajectory!r}")
    params = rotorpy_params(vehicle)
    n = int(params["num_rotors"])
    m = float(params["mass"])
    w_enu = enu_to_ned(wind_W)  # the map is its own inverse
    x0 = np.array([0.0, 0.0, altitude])
    hover_speed = math.sqrt(m * G_ROTORPY / (n * params["k_eta"]))
    state = {"x": x0.copy(), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
             "wind": w_enu.copy(), "rotor_speeds": np.full(n, hover_speed)}
    quad = _pushed_multirotor_class()(params, initial_state=state, control_abstraction="cmd_motor_speeds",
                                      aero=True)
    ctrl = SE3Control(params)
    if not (math.isfinite(radius) and radius > 0 and math.isfinite(speed) and speed >= 0):
        raise ParameterError("fly", f"needs radius > 0 m and speed >= 0 m/s, got {radius!r}, {speed!r}")
    R_c, om_c = float(radius), speed / float(radius)

    def ref(t):
        z = np.zeros(3)
        if trajectory == "hover":
            x, v, a, j, s = x0, z, z, z, z
        else:
            # a circle started at rest: the angular rate ramps up over the first 3 s (smoothstep)
            r = min(t / 3.0, 1.0)
            ph = om_c * ((t**3 / 9.0 - t**4 / 54.0) if t < 3.0 else t - 1.5)
            w = om_c * (r**2 * (3 - 2 * r))
            x = x0 + R_c * np.array([math.sin(ph), 1.0 - math.cos(ph), 0.0])
            v = R_c * w * np.array([math.cos(ph), math.sin(ph), 0.0])
            a = R_c * w * w * np.array([-math.sin(ph), math.cos(ph), 0.0])
            j, s = z, z
        return {"x": x, "x_dot": v, "x_ddot": a, "x_dddot": j, "x_ddddot": s, "yaw": 0.0, "yaw_dot": 0.0,
                "yaw_ddot": 0.0}

    pushes = tuple(pushes)
    for p in pushes:
        if not isinstance(p, Push):
            raise ParameterError("pushes", f"must be Push objects, got {type(p).__name__}")
    K = int(round(duration / dt))
    rows = np.empty((K, 3 + 3 + n + 3 + 3 + 4 + 3 + 3 + 1 + n + 3 + 3))
    for k in range(K):
        t = k * dt
        f_enu = np.zeros(3)
        for p in pushes:
            if p.start <= t < p.end:
                f_enu += enu_to_ned(p.force_W)
        quad.f_ext_W = f_enu
        state["wind"] = w_enu.copy()
        u = ctrl.update(t, state, ref(t))
        sd = quad.statedot(state, u, dt)
        R = Rotation.from_quat(state["q"]).as_matrix()
        acc_B = R.T @ (sd["vdot"] - np.array([0.0, 0.0, -G_ROTORPY]))
        # everything but the rotors' k_eta ϖ² thrust and gravity: the push and RotorPy's aerodynamics
        thrust = params["k_eta"] * float(np.sum(state["rotor_speeds"] ** 2))
        f_ext = m * acc_B - np.array([0.0, 0.0, thrust])
        rows[k] = np.concatenate([acc_B, state["w"], state["rotor_speeds"], state["x"], state["v"],
                                  state["q"], f_enu, w_enu, [bool(np.any(f_enu != 0))],
                                  state["rotor_speeds"], state["v"], R @ f_ext])
        state = quad.step(state, u, dt)
    names = ([f"meas_acc_B_{c}" for c in "xyz"] + [f"meas_gyro_B_{c}" for c in "xyz"]
             + [f"meas_omega_{i}" for i in range(n)] + [f"meas_p_W_{c}" for c in "xyz"]
             + [f"meas_v_W_{c}" for c in "xyz"] + [f"meas_q_WB_{c}" for c in "xyzw"]
             + [f"true_f_contact_W_{c}" for c in "xyz"] + [f"true_wind_W_{c}" for c in "xyz"]
             + ["true_contact"] + [f"true_omega_{i}" for i in range(n)] + [f"true_v_W_{c}" for c in "xyz"]
             + [f"true_f_ext_W_{c}" for c in "xyz"])
    df = pd.DataFrame(rows, columns=names)
    df.insert(0, "t", np.arange(K) * dt)
    df = df[["t"] + [c for c in names if not c.startswith("meas_q_WB")][:3 + 3 + n + 3 + 3]
            + [f"meas_q_WB_{c}" for c in "wxyz"] + names[3 + 3 + n + 3 + 3 + 4:]]
    df["true_contact"] = df["true_contact"].astype(bool)
    if noise:
        s = SENSOR_PRESETS["realistic"]
        rng = np.random.default_rng(seed)
        for base, std in (("meas_acc_B", s.accel_noise_density / math.sqrt(dt)),
                          ("meas_gyro_B", s.gyro_noise_density / math.sqrt(dt)),
                          ("meas_p_W", s.pos_noise), ("meas_v_W", s.vel_noise)):
            for c in "xyz":
                df[f"{base}_{c}"] += rng.normal(0.0, std, K)
        for i in range(n):
            df[f"meas_omega_{i}"] += rng.normal(0.0, s.omega_noise, K)
    df.attrs.update(frame=FRAME, quat_order=QUAT_ORDER, vehicle=vehicle)
    return df


def write_log(df: pd.DataFrame, path) -> object:
    """Write a :func:`fly` log to ``.csv`` or ``.parquet`` with its convention declared; atomic.

    CSV: first line ``# aerowrench: frame=enu-flu quat=wxyz``, then the table (shortest round-trip
    floats). Parquet: schema metadata ``aerowrench.frame`` and ``aerowrench.quat_order``.
    """
    from pathlib import Path

    from ..atomic import atomic_path

    path = Path(path)
    frame, quat = df.attrs.get("frame", FRAME), df.attrs.get("quat_order", QUAT_ORDER)
    if path.suffix == ".csv":
        with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(f"# aerowrench: frame={frame} quat={quat}\n")
            df.to_csv(fh, index=False, lineterminator="\n")
    elif path.suffix in (".parquet", ".pq"):
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(df, preserve_index=False)
        md = dict(table.schema.metadata or {})
        md[b"aerowrench.frame"] = frame.encode()
        md[b"aerowrench.quat_order"] = quat.encode()
        with atomic_path(path) as tmp:
            pq.write_table(table.replace_schema_metadata(md), str(tmp))
    else:
        raise ParameterError("path", f"{path}: a log is written as .csv or .parquet")
    return path
