"""Sensor models and the measurement record estimators consume (SPEC §1, §4).

Estimators see only :class:`Measurement` objects, never the plant's truth.

Noise figures of :data:`REALISTIC` (a small quadrotor with a MEMS IMU and an
EKF state estimate):

- accelerometer / gyroscope white noise densities 1.86e-3 m/s²/√Hz and
  1.87e-4 rad/s/√Hz: the ADIS16448 figures used by PX4's and RotorS' Gazebo
  IMU plugins; the per-sample standard deviation is ``density·sqrt(rate)``;
- turn-on biases after calibration 0.02 m/s² and 1e-3 rad/s (1-sigma per
  axis), an order of magnitude below the uncalibrated turn-on figures of that
  datasheet;
- rotor speed 5 rad/s (1-sigma): ESC electrical-rpm telemetry quantisation at
  100 Hz;
- state estimate position 1 cm, velocity 2 cm/s, attitude 0.2° (1-sigma):
  an EKF fusing a motion-capture or RTK fix;
- motor electrical power (ESC current × voltage telemetry, where the plant models
  power): 1-sigma ``sqrt((0.02 P)² + (0.05 W)²)`` per sample, i.e. 2 % of reading (a
  shunt or Hall current sensor after its gain calibration, bus voltage to ~0.1 %) plus
  an offset noise of 0.05 W (current resolution ~ 5 mA at a 10 V bus).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .rotations import quat_exp, quat_mul

__all__ = ["Measurement", "SensorParams", "PERFECT", "REALISTIC", "SensorModel", "SENSOR_PRESETS",
           "SensorFault", "apply_faults", "FAULT_CHANNELS", "FAULT_KINDS"]


@dataclass(frozen=True)
class Measurement:
    """One sample of everything a vehicle measures.

    Attributes
    ----------
    t : float
        Time (s).
    acc_B : array, shape (..., 3)
        Accelerometer specific force at the CoM, body FRD (m/s²); at hover
        about ``(0, 0, -g)``.
    gyro_B : array, shape (..., 3)
        Body angular rates, body FRD (rad/s).
    omega : array, shape (..., n)
        Rotor speeds (rad/s). For logs with only motor commands, the
        equivalent speeds ``sqrt(T_i / k_f)`` of the vehicle's thrust model.
    p_W, v_W : array, shape (..., 3)
        State-estimate position (m) and velocity (m/s), world NED.
    q_WB : array, shape (..., 4)
        State-estimate attitude, unit quaternion (w, x, y, z), body to world.
    power : array, shape (..., n), optional
        Electrical power per motor (W), where measured; None where the plant or log
        has no power.
    """

    t: float
    acc_B: np.ndarray
    gyro_B: np.ndarray
    omega: np.ndarray
    p_W: np.ndarray
    v_W: np.ndarray
    q_WB: np.ndarray
    power: np.ndarray | None = None


@dataclass(frozen=True)
class SensorParams:
    """Noise and bias of every sensor (1-sigma, per axis), validated on creation.

    Parameters
    ----------
    accel_noise_density : float
        Accelerometer white noise (m/s²/√Hz).
    accel_bias : float
        Accelerometer constant bias drawn per run (m/s²).
    gyro_noise_density : float
        Gyroscope white noise (rad/s/√Hz).
    gyro_bias : float
        Gyroscope constant bias drawn per run (rad/s).
    omega_noise : float
        Rotor speed white noise (rad/s).
    pos_noise, vel_noise : float
        State-estimate position (m) and velocity (m/s) white noise.
    att_noise : float
        State-estimate attitude white noise, a rotation angle per axis (rad).
    power_noise_rel : float
        Motor power white noise relative to the reading (1-sigma fraction).
    power_noise_abs : float
        Motor power white noise independent of the reading (W); the two add in quadrature.
    omega_rate_hz, power_rate_hz : float
        Sample rates of the rotor speed and motor power telemetry (Hz); between samples the last
        value is held. 0: a new sample every control step.
    name : str
    """

    accel_noise_density: float = 0.0
    accel_bias: float = 0.0
    gyro_noise_density: float = 0.0
    gyro_bias: float = 0.0
    omega_noise: float = 0.0
    pos_noise: float = 0.0
    vel_noise: float = 0.0
    att_noise: float = 0.0
    power_noise_rel: float = 0.0
    power_noise_abs: float = 0.0
    omega_rate_hz: float = 0.0
    power_rate_hz: float = 0.0
    name: str = "custom"

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            if f == "name":
                continue
            v = getattr(self, f)
            if not (isinstance(v, int | float) and math.isfinite(v)) or v < 0:
                raise ParameterError(f"SensorParams.{f}", f"must be a finite value >= 0, got {v!r}")

    @property
    def is_perfect(self) -> bool:
        """True when every noise and bias figure is zero (the name plays no part)."""
        return all(getattr(self, f) == 0 for f in self.__dataclass_fields__
                   if f not in ("name", "omega_rate_hz", "power_rate_hz"))

    def sample_std(self, dt: float) -> dict[str, float]:
        """Per-sample white-noise standard deviations at sample period ``dt`` (s)."""
        rate = 1.0 / dt
        return {
            "acc": self.accel_noise_density * math.sqrt(rate),
            "gyro": self.gyro_noise_density * math.sqrt(rate),
            "omega": self.omega_noise,
            "pos": self.pos_noise,
            "vel": self.vel_noise,
            "att": self.att_noise,
        }


PERFECT = SensorParams(name="perfect")
REALISTIC = SensorParams(
    accel_noise_density=1.86e-3,
    accel_bias=0.02,
    gyro_noise_density=1.87e-4,
    gyro_bias=1e-3,
    omega_noise=5.0,
    pos_noise=0.01,
    vel_noise=0.02,
    att_noise=math.radians(0.2),
    power_noise_rel=0.02,
    power_noise_abs=0.05,
    name="realistic",
)
SENSOR_PRESETS = {"perfect": PERFECT, "realistic": REALISTIC}


class SensorModel:
    """Draws measurements from the truth with seeded noise and per-run biases.

    Parameters
    ----------
    params : SensorParams
    n_rotors : int
    seed : int
        Seed of the noise generator; biases are drawn at construction.

    Notes
    -----
    The white noise is drawn up front, in blocks of :attr:`BLOCK` samples, from two seeded streams:
    one row of ``15 + n`` standard normals per sample (accelerometer, gyroscope, position, velocity,
    attitude, rotor speeds, in that order) and, from a stream of its own, one row of ``n`` for the
    motor powers. :meth:`draw` hands out the rows of the next samples at once (what the compiled
    closed loop, :mod:`aerowrench.sim.compiled`, reads); :meth:`measure` takes one row per sample
    from the same blocks, so both see the same numbers. A stream gives the same numbers however it
    is cut into blocks.
    """

    #: samples of noise drawn at a time
    BLOCK = 512

    def __init__(self, params: SensorParams, n_rotors: int, seed: int = 0):
        self.params = params
        self.n_rotors = n_rotors
        self.rng = np.random.default_rng(seed)
        # power noise from its own stream: the other noise of a seed is the same with or without it
        self.power_rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
        self.acc_bias = self.rng.normal(0.0, params.accel_bias, 3)
        self.gyro_bias = self.rng.normal(0.0, params.gyro_bias, 3)
        self._held = {}
        self._blocks = [np.empty((0, 15 + n_rotors)), np.empty((0, n_rotors))]
        self._pos = [0, 0]

    def _rows(self, stream: int, count: int, block: int | None = None) -> np.ndarray:
        """The next ``count`` rows of a noise stream (0: white noise, 1: power), refilled in blocks
        of ``block`` rows (default :attr:`BLOCK`; 0: only the rows missing)."""
        buf, i = self._blocks[stream], self._pos[stream]
        if i + count > buf.shape[0]:
            rng = self.rng if stream == 0 else self.power_rng
            left = buf.shape[0] - i
            fresh = rng.standard_normal((max(count - left, self.BLOCK if block is None else block),
                                         buf.shape[1]))
            buf, i = (fresh if left == 0 else np.concatenate([buf[i:], fresh])), 0
            self._blocks[stream] = buf
        self._pos[stream] = i + count
        return buf[i:i + count]

    def _take(self, stream: int, count: int) -> np.ndarray:
        """The next ``count`` rows of a stream as an array of the caller's own."""
        buf, i = self._blocks[stream], self._pos[stream]
        rows = self._rows(stream, count, block=0)
        if i == 0 and buf is not self._blocks[stream] and rows.shape[0] == self._blocks[stream].shape[0]:
            # drawn afresh, exactly these rows: no one else reads them, so no copy
            self._blocks[stream] = self._blocks[stream][:0]
            self._pos[stream] = 0
            return rows
        return rows.copy()

    def draw(self, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
        """The standard-normal noise of the next ``n_samples`` samples, drawn up front.

        Returns
        -------
        white : (n_samples, 15 + n) the rows :meth:`measure` would take (accelerometer 0:3, gyroscope
            3:6, position 6:9, velocity 9:12, attitude 12:15, rotor speeds 15:), scaled there by the
            per-sample standard deviations
        power : (n_samples, n) the motor-power rows (used where power is measured)

        With perfect sensors (:attr:`SensorParams.is_perfect`) nothing is drawn (zeros), as
        :meth:`measure` draws nothing then.
        """
        if self.params.is_perfect:
            return np.zeros((n_samples, 15 + self.n_rotors)), np.zeros((n_samples, self.n_rotors))
        # only the rows asked for are drawn (a stream gives the same numbers however it is cut)
        return self._take(0, n_samples), self._take(1, n_samples)

    def _hold(self, key: str, rate: float, t: float, value):
        """Zero-order hold of a telemetry channel sampled at ``rate`` Hz (0: every call)."""
        if value is None or rate <= 0:
            return value
        last = self._held.get(key)
        if last is None or t - last[0] >= 1.0 / rate - 1e-9:
            self._held[key] = (t, value)
            return value
        return last[1]

    def measure(
        self,
        t: float,
        dt: float,
        p_W: np.ndarray,
        v_W: np.ndarray,
        q_WB: np.ndarray,
        w_B: np.ndarray,
        acc_B: np.ndarray,
        omega: np.ndarray,
        power: np.ndarray | None = None,
    ) -> Measurement:
        """One measurement of the true state.

        Parameters
        ----------
        t, dt : float
            Time and sample period (s).
        p_W, v_W : array (3,)
            True position (m) and velocity (m/s), world NED.
        q_WB : array (4,)
            True attitude (w, x, y, z).
        w_B : array (3,)
            True body rates (rad/s).
        acc_B : array (3,)
            True specific force at the CoM, body frame (m/s²).
        omega : array (n,)
            True rotor speeds (rad/s).
        power : array (n,), optional
            True electrical power per motor (W); None: not measured (``Measurement.power`` None).

        Notes
        -----
        The power noise comes from a generator of its own (spawned from ``seed``), so a run's
        other noise does not depend on whether power is measured.
        """
        p = self.params
        if p.is_perfect:  # by the numbers, not the name: replace(PERFECT, ...) adds noise
            return Measurement(t, acc_B.copy(), w_B.copy(),
                               self._hold("omega", p.omega_rate_hz, t, omega.copy()), p_W.copy(),
                               v_W.copy(), q_WB.copy(),
                               self._hold("power", p.power_rate_hz, t,
                                          None if power is None else np.array(power, dtype=float)))
        s = p.sample_std(dt)
        n = self._rows(0, 1)[0]
        q = quat_mul(q_WB, quat_exp(s["att"] * n[12:15]))
        P = None
        if power is not None:
            power = np.asarray(power, dtype=float)
            sd = np.sqrt((p.power_noise_rel * power) ** 2 + p.power_noise_abs**2)
            P = power + sd * self._rows(1, 1)[0]
        return Measurement(
            t,
            acc_B + self.acc_bias + s["acc"] * n[0:3],
            w_B + self.gyro_bias + s["gyro"] * n[3:6],
            self._hold("omega", p.omega_rate_hz, t, omega + s["omega"] * n[15:]),
            p_W + s["pos"] * n[6:9],
            v_W + s["vel"] * n[9:12],
            q,
            self._hold("power", p.power_rate_hz, t, P),
        )


#: Measurement fields a fault can hit, by channel name (as the observer's validity layer names them).
FAULT_CHANNELS = {"acc": "acc_B", "gyro": "gyro_B", "omega": "omega", "pos": "p_W", "vel": "v_W",
                  "att": "q_WB", "power": "power"}
FAULT_KINDS = ("nan", "dropout", "spike", "stuck")


@dataclass(frozen=True)
class SensorFault:
    """A fault injected into one measurement channel (simulation only; the truth is untouched).

    Parameters
    ----------
    channel : {"acc", "gyro", "omega", "pos", "vel", "att", "power"}
    kind : {"nan", "dropout", "spike", "stuck"}
        ``nan``: one sample is NaN (at ``start``); ``dropout``: the channel reads NaN (no data) for
        ``duration``; ``spike``: one sample is multiplied by ``factor`` (a bit error); ``stuck``:
        the channel repeats its value at ``start`` for ``duration``.
    start : float, s
    duration : float, s (dropout, stuck)
    factor : float (spike)
    """

    channel: str
    kind: str
    start: float
    duration: float = 0.0
    factor: float = 1e6

    def __post_init__(self):
        if self.channel not in FAULT_CHANNELS:
            raise ParameterError("SensorFault.channel", f"unknown channel {self.channel!r}; known: "
                                 f"{', '.join(FAULT_CHANNELS)}")
        if self.kind not in FAULT_KINDS:
            raise ParameterError("SensorFault.kind",
                                 f"unknown kind {self.kind!r}; known: {', '.join(FAULT_KINDS)}")
        for f in ("start", "duration", "factor"):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and math.isfinite(v)) or (f != "factor" and v < 0):
                rule = "finite and >= 0" if f != "factor" else "finite"
                raise ParameterError(f"SensorFault.{f}", f"must be {rule}, got {v!r}")

    def active(self, t: float, dt: float) -> bool:
        """Whether the fault acts on the sample at ``t`` (sample period ``dt``)."""
        if self.kind in ("nan", "spike"):
            return self.start - 0.5 * dt <= t < self.start + 0.5 * dt
        return self.start - 1e-9 <= t < self.start + self.duration - 1e-9


def apply_faults(meas: Measurement, faults, dt: float, stuck: dict) -> Measurement:
    """The measurement with the active faults applied. ``stuck`` keeps the frozen values between calls."""
    changes = {}
    for f in faults:
        fld = FAULT_CHANNELS[f.channel]
        v = getattr(meas, fld)
        if v is None:
            continue
        if not f.active(meas.t, dt):
            stuck.pop(id(f), None)
            continue
        if f.kind in ("nan", "dropout"):
            changes[fld] = np.full(np.shape(v), np.nan)
        elif f.kind == "spike":
            changes[fld] = np.asarray(v, dtype=float) * f.factor
        else:
            changes[fld] = stuck.setdefault(id(f), np.array(v, dtype=float))
    if not changes:
        return meas
    from dataclasses import replace

    return replace(meas, **changes)
