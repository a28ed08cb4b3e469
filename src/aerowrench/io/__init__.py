"""Real flight logs: PX4 ULog and CSV/Parquet readers, vehicle identification.

Conventions (SPEC §1): SI units, world NED, body FRD, quaternion (w, x, y, z)
body to world, thrust along -z_B.

- :class:`MeasurementLog`, :func:`read_table`, :func:`write_table`
  (:mod:`aerowrench.io.tabular`): the CSV/Parquet schema of
  :mod:`aerowrench.sim.schema` (``t`` + ``meas_*`` columns).
- :func:`read_ulog`, :func:`vehicle_from_px4_params`
  (:mod:`aerowrench.io.ulog`): PX4 logs on the IMU clock.
- :func:`identify`, :func:`write_vehicle_file`, :func:`read_vehicle_file`
  (:mod:`aerowrench.io.identify`): thrust (and drag) model from hover and
  forward-flight segments; TOML vehicle files.
- :func:`read_log`: either reader, chosen by the file extension.
- :func:`estimate_log`, :func:`identify_log`, :func:`run_estimator`, ...
  (:mod:`aerowrench.io.offline`): estimation and contact detection on a recorded
  flight, what ``aerowrench estimate`` / ``identify`` run; loaded on first use
  (it imports the estimators and detectors, and itself uses :func:`read_log`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .._lazy import lazy_names
from ..errors import LogError

if TYPE_CHECKING:
    from .tabular import MeasurementLog

#: names of :mod:`aerowrench.io.offline`, loaded lazily by :func:`__getattr__`
_OFFLINE_NAMES = ("OfflineResult", "estimate_log", "run_observer", "make_observer", "sensor_noise_from_log",
                  "identify_log", "resolve_vehicle", "LOG_DEFAULTS")
#: every public name -> its submodule; loaded on first use (pandas, pyulog and the estimators are
#: imported only by what needs them)
_LAZY = {**dict.fromkeys(_OFFLINE_NAMES, "offline"),
         **dict.fromkeys(("IdentificationResult", "find_hover_segments", "identify", "read_vehicle_file",
                          "write_vehicle_file"), "identify"),
         **dict.fromkeys(("MeasurementLog", "log_from_frame", "log_to_frame", "read_table", "write_table"),
                         "tabular"),
         **dict.fromkeys(("MASS_NORMALISED_TAG", "read_ulog", "vehicle_from_px4_params"), "ulog")}

__all__ = [
    "MeasurementLog",
    "read_table",
    "write_table",
    "log_from_frame",
    "log_to_frame",
    "read_ulog",
    "vehicle_from_px4_params",
    "MASS_NORMALISED_TAG",
    "identify",
    "IdentificationResult",
    "find_hover_segments",
    "write_vehicle_file",
    "read_vehicle_file",
    "read_log",
    # offline (lazy)
    *_OFFLINE_NAMES,
]


def read_log(path, vehicle=None, **kwargs) -> tuple[MeasurementLog, dict]:
    """Read a ``.ulg`` (PX4) or ``.csv`` / ``.parquet`` log.

    Returns ``(log, info)``: for ULog ``info`` is ``px4_info`` of
    :func:`read_ulog`; for tables it is ``{}``. Keyword arguments go to the
    reader (``read_table`` accepts ``nan_policy`` and
    ``allow_missing_position``).

    Raises
    ------
    LogError
        Unknown extension, or whatever the reader raises.
    """
    from .tabular import read_table
    from .ulog import read_ulog

    p = Path(path)
    suf = p.suffix.lower()
    if suf == ".ulg":
        return read_ulog(p, vehicle, **kwargs)
    if suf in (".csv", ".parquet", ".pq"):
        log = read_table(p, **kwargs)
        if vehicle is not None and log.n_rotors != vehicle.n_rotors:
            raise LogError(f"{p}: the log has {log.n_rotors} rotors, vehicle {vehicle.name!r} "
                           f"has {vehicle.n_rotors}")
        return log, {}
    raise LogError(f"{p}: unknown log format {suf!r} (expected .ulg, .csv or .parquet)")


__getattr__, __dir__ = lazy_names(__name__, _LAZY)
