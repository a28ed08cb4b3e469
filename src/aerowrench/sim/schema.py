"""Column schema of aerowrench time logs (simulated runs and real-log estimates alike).

One row per control step. Vector columns are split per component with the
suffix ``_x``/``_y``/``_z`` (quaternions ``_w``/``_x``/``_y``/``_z``, rotors
``_0`` … ``_{n-1}``). Prefixes say where a column comes from:

``true_``  ground truth kept by the simulation harness (absent for real logs)
``ref_``   reference trajectory given to the controller
``meas_``  sensor measurements, the only inputs an estimator sees
``cmd_``   controller commands
``est_``   estimator outputs
``det_``   contact detectors: ``det_<name>_stat``, ``det_<name>_threshold``, ``det_<name>_flag``

The ``meas_*`` columns plus ``t`` are also the input schema of
``aerowrench estimate`` for CSV / Parquet logs (SPEC §1 frames: world NED,
body FRD, quaternion (w, x, y, z) mapping body to world, or a declared ENU/FLU
and w-last convention, see :mod:`aerowrench.io.tabular`). The accelerometer
columns are optional there, and the rotor input is any of ``meas_omega_*``,
``meas_motor_cmd_*``, ``meas_pwm_*`` or ``meas_thrust_sp`` (:data:`LOG_INPUTS`,
never written by simulated runs).
"""

from __future__ import annotations

import numpy as np

XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")
#: the components of ``est_model_scale``: the terms online adaptation learns
MODEL_TERMS = ("thrust", "power", "rotor_drag", "body_drag", "inflow")

#: (base name, components, unit, description). Rotor columns use components ``"rotors"``.
COLUMNS: list[tuple[str, tuple[str, ...] | str, str, str]] = [
    ("t", (), "s", "time since the start of the run"),
    ("true_p_W", XYZ, "m", "true position of the CoM, world NED"),
    ("true_v_W", XYZ, "m/s", "true velocity of the CoM, world NED"),
    ("true_q_WB", WXYZ, "1", "true attitude quaternion body->world"),
    ("true_w_B", XYZ, "rad/s", "true body angular rates, body FRD"),
    ("true_omega", "rotors", "rad/s", "true rotor speeds"),
    ("true_f_ext_W", XYZ, "N", "true external force at the CoM, world frame"),
    ("true_m_ext_B", XYZ, "N·m", "true external torque about the CoM, body frame"),
    ("true_f_contact_W", XYZ, "N", "contact part of the true external force, world frame"),
    ("true_m_contact_B", XYZ, "N·m", "contact part of the true external torque, body frame"),
    ("true_f_aero_W", XYZ, "N", "aerodynamic part of the true external force, world frame: rotor and "
     "body drag and the thrust change with inflow beyond k_f·ϖ² (0 without an aerodynamic plant)"),
    ("true_m_aero_B", XYZ, "N·m", "aerodynamic part of the true external torque about the CoM, body frame"),
    ("true_wind_W", XYZ, "m/s", "wind (air velocity) at the vehicle, world NED; airspeed is v_W - wind"),
    ("true_power", "rotors", "W", "true electrical power per motor, from the motor model "
     "(only with an aerodynamic plant)"),
    ("true_aero_power", "rotors", "W", "true ideal aerodynamic power per rotor T_i·(v_i + V_c,i) "
     "(only with an aerodynamic plant)"),
    ("true_contact_point_B", XYZ, "m", "true contact point, body FRD (normal-force-weighted mean of the "
     "contact points; NaN without contact; localisation runs only)"),
    ("true_contact", (), "bool", "a contact acts at this step (a contact disturbance, or the plant reports "
     "a contact force, e.g. MuJoCo's world contacts)"),
    ("true_disturbed", (), "bool", "any external wrench (contact, force disturbance, payload) acts, "
     "or the wind is not zero"),
    ("ref_p_W", XYZ, "m", "reference position, world NED"),
    ("ref_v_W", XYZ, "m/s", "reference velocity, world NED"),
    ("ref_a_W", XYZ, "m/s²", "reference acceleration, world NED"),
    ("ref_yaw", (), "rad", "reference yaw"),
    ("meas_acc_B", XYZ, "m/s²", "accelerometer specific force at the CoM, body FRD"),
    ("meas_gyro_B", XYZ, "rad/s", "gyroscope body rates, body FRD"),
    ("meas_omega", "rotors", "rad/s", "measured rotor speeds"),
    ("meas_power", "rotors", "W", "measured electrical power per motor, ESC current × voltage "
     "(only where measured)"),
    ("meas_motor_cmd", "rotors", "1", "real logs: normalised motor signal 0..1 (what the ESC is sent); "
     "thrust through the vehicle file's [actuator] curve, PX4's f·x² + (1-f)·x with f = THR_MDL_FAC "
     "(0 for PX4's actuator_motors, already relative thrust)"),
    ("meas_pwm", "rotors", "µs", "real logs: PWM pulse width or raw motor command; x = (pwm - pwm_min)/"
     "(pwm_max - pwm_min) through the identified thrust curve (at least quadratic)"),
    ("meas_thrust_sp", (), "1", "real logs: collective thrust setpoint 0..1 (fraction of the largest "
     "collective thrust, thrust-linear); every rotor gets the same thrust, so no torque information"),
    ("meas_battery_v", (), "V", "real logs: battery voltage; with the [actuator] table's v_ref the command "
     "is compensated as x·V/v_ref"),
    ("meas_p_W", XYZ, "m", "state-estimate position, world NED"),
    ("meas_v_W", XYZ, "m/s", "state-estimate velocity, world NED"),
    ("meas_q_WB", WXYZ, "1", "state-estimate attitude body->world"),
    ("cmd_thrust", (), "N", "commanded collective thrust"),
    ("cmd_m_B", XYZ, "N·m", "commanded body torque (before allocation)"),
    ("cmd_omega", "rotors", "rad/s", "rotor speed commands after allocation and saturation"),
    ("cmd_compensating", (), "bool", "the controller was given the estimated wrench to compensate (False "
     "while the estimate is invalid: it then flies without compensation)"),
    ("est_f_ext_W", XYZ, "N", "estimated external force, world frame"),
    ("est_m_ext_B", XYZ, "N·m", "estimated external torque, body frame"),
    ("est_wind_W", XYZ, "m/s", "estimated wind, world NED (wind-estimation runs only)"),
    ("est_f_aero_W", XYZ, "N", "aerodynamic force predicted by the estimator's model at the estimated "
     "airspeed, world frame"),
    ("est_m_aero_B", XYZ, "N·m", "aerodynamic torque predicted by the estimator's model, body frame"),
    ("est_f_contact_W", XYZ, "N", "estimated contact force: the external force less the aerodynamic model"),
    ("est_m_contact_B", XYZ, "N·m", "estimated contact torque: the external torque less the aerodynamic "
     "model"),
    ("est_valid", (), "bool", "the estimate rests on fresh measurements: every channel the observer uses "
     "had a sample accepted by the validity layer within its gap (detectors are off while False)"),
    ("est_saturated", (), "bool", "a rotor at a speed limit (within the observer's saturation margin): the "
     "vehicle cannot follow its commands (detectors are off while True)"),
    ("est_model_valid", (), "bool", "the rotor speeds and the estimated airspeed lie where the vehicle's "
     "and the aerodynamic model hold (detectors are off while False)"),
    ("est_model_scale", MODEL_TERMS, "1", "online adaptation: the aerodynamic model's learnt terms, as "
     "factors on the model (1: as fitted): thrust gain g_T (force balance), power gain g_P, rotor drag "
     "s_R, body drag s_B (= s_R unless the drag is learnt), inflow term g_λ (1 unless the drag is learnt)"),
    ("est_model_scale_std", MODEL_TERMS, "1", "online adaptation: the 1-sigma of each learnt term's "
     "logarithm, its relative uncertainty (the prior's, 0.03 for the gains and 0.3 for the drag and "
     "the inflow term, where the flight has not taught it; 0 for g_λ unless the drag is learnt)"),
    ("est_drag_learnt", (), "s", "online adaptation: seconds of samples the drag scales and the inflow "
     "term have been learnt from (0 without [wind] adapt_drag, or on a flight that has not manoeuvred "
     "through the air: the model's drag)"),
    ("est_contact_point_B", XYZ, "m", "estimated contact point on the hull, body FRD (particle-filter "
     "mean; NaN while no contact is flagged; localisation runs only)"),
    ("est_contact_point_std_B", XYZ, "m", "standard deviation of the contact point estimate per body axis "
     "(particle spread)"),
]


#: Columns written only where the quantity exists (a plant with a motor power model).
OPTIONAL: frozenset[str] = frozenset({"true_power", "true_aero_power", "meas_power"})

#: Actuator inputs of real logs (read by :mod:`aerowrench.io.tabular`, turned into equivalent rotor speeds
#: by the vehicle file's actuator model); simulated runs never write them.
LOG_INPUTS: frozenset[str] = frozenset({"meas_motor_cmd", "meas_pwm", "meas_thrust_sp", "meas_battery_v"})

#: Columns written only by runs with online wind estimation and discrimination.
WIND: frozenset[str] = frozenset({"est_wind_W", "est_f_aero_W", "est_m_aero_B", "est_f_contact_W",
                                  "est_m_contact_B"})

#: Columns written only by runs whose wind filter adapts the model online (``[wind] adapt``).
ADAPT: frozenset[str] = frozenset({"est_model_scale", "est_model_scale_std", "est_drag_learnt"})

#: Columns written only by runs with contact localisation (``simulate(..., localiser=...)``).
LOCALISATION: frozenset[str] = frozenset({"true_contact_point_B", "est_contact_point_B",
                                          "est_contact_point_std_B"})


def expand(base: str, comps: tuple[str, ...] | str, n_rotors: int) -> list[str]:
    """Column names of one schema entry."""
    if comps == "rotors":
        return [f"{base}_{i}" for i in range(n_rotors)]
    if not comps:
        return [base]
    return [f"{base}_{c}" for c in comps]


def columns(n_rotors: int, prefixes: tuple[str, ...] | None = None, optional: bool = False,
            localisation: bool = False, wind: bool = False, adapt: bool = False) -> list[str]:
    """All fixed column names for a vehicle with ``n_rotors`` rotors (detector columns excluded).

    ``optional``: include the :data:`OPTIONAL` ones (rotor power), which a run has only when
    its plant models power. ``localisation``: include the :data:`LOCALISATION` ones. ``wind``,
    ``adapt``: the :data:`WIND` ones, and of those with online adaptation the :data:`ADAPT` ones.
    """
    out: list[str] = []
    for base, comps, _, _ in COLUMNS:
        if base in OPTIONAL and not optional:
            continue
        if base in LOG_INPUTS:
            continue
        if base in LOCALISATION and not localisation:
            continue
        if base in WIND and not wind:
            continue
        if base in ADAPT and not (wind and adapt):
            continue
        if prefixes is None or base == "t" or base.startswith(prefixes):
            out += expand(base, comps, n_rotors)
    return out


def detector_columns(name: str) -> list[str]:
    """The three columns a detector called ``name`` writes."""
    return [f"det_{name}_stat", f"det_{name}_threshold", f"det_{name}_flag"]


def markdown_table() -> str:
    """The schema as a Markdown table (docs/log-schema.md is generated from it)."""
    lines = ["| column | unit | meaning |", "|---|---|---|"]
    for base, comps, unit, desc in COLUMNS:
        if comps == "rotors":
            name = f"`{base}_0` … `{base}_{{n-1}}`"
        elif comps:
            name = f"`{base}_{{{','.join(comps)}}}`"
        else:
            name = f"`{base}`"
        lines.append(f"| {name} | {unit} | {desc} |")
    lines.append("| `det_<name>_stat` | — | detector test statistic (seed: ‖m_B − m̂_ext‖ in N·m; "
                 "chi2: Mahalanobis d² of the normalised residual) |")
    lines.append("| `det_<name>_threshold` | — | detector threshold in the units of its statistic |")
    lines.append("| `det_<name>_flag` | bool | contact declared at this step |")
    return "\n".join(lines)


def widths(n_rotors: int) -> dict[str, tuple[str, ...]]:
    """Base name → its column names, for every schema entry (detector bases are ``det_<name>``)."""
    return {base: tuple(expand(base, comps, n_rotors)) for base, comps, _, _ in COLUMNS}


def flatten(values: dict, n_rotors: int = 0) -> dict:
    """``{base: value}`` (vectors as arrays, detectors as (stat, threshold, flag)) → ``{column: value}``."""
    out: dict = {}
    for base, v in values.items():
        if base.startswith("det_"):
            s, thr, flag = v
            out[f"{base}_stat"], out[f"{base}_threshold"] = float(s), float(thr)
            out[f"{base}_flag"] = bool(flag)
            continue
        comps = _COMPS[base]
        names = expand(base, comps, n_rotors or (len(v) if comps == "rotors" else 0))
        if len(names) == 1 and not comps:
            out[names[0]] = v if isinstance(v, bool | np.bool_) else float(v)
        else:
            a = np.asarray(v, dtype=float).reshape(-1)
            for c, x in zip(names, a, strict=True):
                out[c] = float(x)
    return out


class Recorder:
    """A log being written one row at a time, by schema base names (no column positions in callers).

    Parameters
    ----------
    columns : list of str
        The log's columns (:func:`columns` + :func:`detector_columns`), in order.
    n_rows : int
        Rows to allocate.
    n_rotors : int

    :meth:`write` takes one row as ``{base: value}``: a schema base name (``"true_p_W"``,
    ``"meas_omega"``, ``"cmd_thrust"``) with its vector or scalar, or ``"det_<name>"`` with
    ``(stat, threshold, flag)``. Every column of the log must be written exactly once per row.
    """

    def __init__(self, columns: list[str], n_rows: int, n_rotors: int):
        self.columns = list(columns)
        self._index = {c: i for i, c in enumerate(self.columns)}
        if len(self._index) != len(self.columns):
            raise ValueError("duplicate log columns")
        self.data = np.full((n_rows, len(self.columns)), np.nan)
        self._slices: dict[str, slice] = {}
        self._n = n_rotors
        self._bools = [c for c in self.columns if c.endswith("_flag") or _is_bool(c)]

    def _slice(self, base: str) -> slice:
        s = self._slices.get(base)
        if s is None:
            if base.startswith("det_"):
                names = [f"{base}_stat", f"{base}_threshold", f"{base}_flag"]
            else:
                names = expand(base, _COMPS[base], self._n)
            i = [self._index[c] for c in names]  # KeyError: a value the log has no column for
            if i != list(range(i[0], i[0] + len(i))):
                raise ValueError(f"columns of {base!r} are not contiguous")
            s = self._slices[base] = slice(i[0], i[0] + len(i))
        return s

    def write(self, k: int, row: dict) -> None:
        """Row ``k``: every column, by base name."""
        r = self.data[k]
        n = 0
        for base, v in row.items():
            s = self._slice(base)
            r[s] = v
            n += s.stop - s.start
        if n != r.shape[0]:
            raise ValueError(f"row {k}: {n} of {r.shape[0]} columns written")

    def frame(self, n_rows: int | None = None):
        """The log as a DataFrame (flags and truth booleans as bool); refuses unwritten cells."""
        import pandas as pd

        D = self.data if n_rows is None else self.data[:n_rows]
        loc = set(expand("true_contact_point_B", XYZ, 0)) | set(expand("est_contact_point_B", XYZ, 0)) | set(
            expand("est_contact_point_std_B", XYZ, 0))
        # NaN is a legal value only where the schema says so (contact points without a contact)
        check = [i for i, c in enumerate(self.columns) if c not in loc]
        if np.isnan(D[:, check]).all(axis=0).any():
            missing = [self.columns[i] for i in check if np.isnan(D[:, i]).all()]
            raise ValueError(f"log columns never written: {', '.join(missing[:8])}")
        df = pd.DataFrame(D, columns=self.columns)
        for c in self._bools:
            df[c] = df[c].astype(bool)
        return df


def frame_from_blocks(columns, floats: np.ndarray, float_at: np.ndarray, bools: np.ndarray,
                      bool_at: np.ndarray):
    """A log DataFrame made from two column blocks, without copying them.

    Parameters
    ----------
    columns : pandas.Index or list of str
        The log's columns, in order.
    floats : (F, N) float array, C-contiguous
        The float columns, one row each, at positions ``float_at`` (F,) of ``columns``.
    bools : (B, N) bool array, C-contiguous
        The boolean columns, at positions ``bool_at`` (B,); together the positions are every column once.

    The DataFrame takes the blocks as they are (the same frame as ``pd.DataFrame`` of the columns
    would be, without its per-column work); with a pandas that lacks
    ``pandas.api.internals.create_dataframe_from_blocks`` it is built column by column.
    """
    import pandas as pd

    cols = columns if isinstance(columns, pd.Index) else pd.Index(columns)
    n_rows = floats.shape[1] if floats.shape[0] else bools.shape[1]
    try:
        from pandas.api.internals import create_dataframe_from_blocks
    except ImportError:  # pandas < 3
        data = dict.fromkeys(cols)
        for j, i in enumerate(float_at):
            data[cols[i]] = floats[j]
        for j, i in enumerate(bool_at):
            data[cols[i]] = bools[j]
        return pd.DataFrame(data, columns=cols)
    blocks = [(a, np.asarray(at, dtype=np.intp))
              for a, at in ((floats, float_at), (bools, bool_at)) if len(at)]
    return create_dataframe_from_blocks(blocks, index=pd.RangeIndex(n_rows), columns=cols)


def _is_bool(col: str) -> bool:
    return _UNITS.get(col) == "bool"


_COMPS = {base: comps for base, comps, _, _ in COLUMNS}
_UNITS = {base: unit for base, _, unit, _ in COLUMNS}
