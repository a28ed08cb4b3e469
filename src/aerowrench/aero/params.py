"""Aerodynamic parameters of the built-in plant (SPEC §5), with one preset per vehicle preset.

Conventions (SPEC §1): SI units; body frame FRD, thrust along ``-z_B``; world
NED. :class:`AeroParams` is what :class:`aerowrench.plant.dynamics.RigidBodyPlant`
uses when given ``aero=``; it is the *plant's* truth. An estimator never sees
it: it identifies its own, simpler model in the virtual wind tunnel
(:mod:`aerowrench.aero.windtunnel`).

What the plant computes from these numbers, per physics step (see
:mod:`aerowrench.aero.fast` for the equations):

- rotor drag per hub ``f_i = -ϖ_i·A_d·v_hub_i`` with ``v_hub_i = R_WBᵀ(v_W - w_W) + w_B × r_i``,
  applied at the hub (so it makes a torque), ``A_d = diag(rotor_drag)``;
- body drag ``-½ ρ C_D A ‖v_r‖ v_r`` at the centre of mass;
- per-rotor blade-element/momentum thrust ``T_i = k_f ϖ² - k_inflow ϖ (V_c + v_i - v_h0)``
  with ``v_i`` from Glauert's equation at that thrust (:func:`aerowrench.aero.rotor.thrust_with_inflow`);
- the change of each rotor's reaction torque with its induced + climb power,
  ``ΔQ_i = (P_a,i - P_h0,i)/ϖ_i`` (``inflow_torque``);
- ideal aerodynamic power ``P_a,i = T_i (v_i + V_c,i)`` and electrical power
  from :class:`aerowrench.aero.rotor.MotorPowerModel`.

Coefficient sources (each preset's ``source`` says the same, per number):

- rotor drag: RotorS / PX4 SITL ``rotor_drag_coefficient = 8.06428e-5`` (Hummingbird and
  Iris models) for ``seed`` and ``large``; Förster 2015 (ETH, Crazyflie 2.0 system
  identification) ``K_aero,xy = 9.1785e-7`` for ``small``; for ``heavy`` (no airframe
  data) the thrust-tilt scaling of blade flapping, ``d ∝ k_f / R`` (flapping tilt
  ∝ advance ratio ``V/(ϖR)``, in-plane force ≈ ``T·tilt``), with the seed preset's
  constant ``d·R/k_f = 1.448``;
- ``d_z = 0`` everywhere: the axial effect is modelled physically by the inflow
  thrust (a lumped ``d_z`` would count it twice). Förster's identified Crazyflie
  ``K_aero,z = 10.311e-7`` is what a lumped model sees of it; the ``small`` preset's
  inflow model gives a hover heave damping equivalent to ``d_z ≈ 5e-6`` (see
  :func:`equivalent_heave_drag`), so the plant damps vertical airspeed more than that
  identification: stated, not tuned;
- ``k_inflow`` from the propeller's zero-thrust advance ratio ``J0`` (thrust vanishes
  when the blades' inflow angle reaches their pitch, ``J0 ≈ 1.1·P/D`` for ordinary
  fixed-pitch propellers): :func:`k_inflow_from_zero_thrust`; for ``seed`` the
  colleague's blade-element value :data:`aerowrench.aero.rotor.K_INFLOW_DEFAULT`
  (σ = 0.10, a = 5.5), which corresponds to ``J0 = 0.60`` for its 8x4.5 in props;
- body drag area ``C_D·A``: frontal area of hub, battery and payload × C_D ≈ 1
  (bluff body), per preset below;
- motor model: hover figure of merit and motor/ESC efficiency chosen so that the
  preset's hover electrical power matches its class's endurance (stated per preset).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import ParameterError
from .drag import CD_AREA_BODY_DEFAULT, D_XY_ROTOR_DEFAULT
from .rotor import K_INFLOW_DEFAULT, RHO_SEA_LEVEL, MotorPowerModel

__all__ = [
    "AeroParams",
    "AERO_PRESETS",
    "aero_preset",
    "k_inflow_from_zero_thrust",
    "equivalent_heave_drag",
    "ROTOR_DRAG_TILT_CONSTANT",
]

#: ``d_xy·R/k_f`` of the seed preset (RotorS Hummingbird drag, R = 0.10 m, k_f = 5.57e-6): the
#: dimensionless constant of the thrust-tilt scaling used where no airframe data exist.
ROTOR_DRAG_TILT_CONSTANT = D_XY_ROTOR_DEFAULT * 0.10 / 5.57e-6


def k_inflow_from_zero_thrust(k_f: float, radius: float, J0: float, rho: float = RHO_SEA_LEVEL) -> float:
    """Inflow thrust gain ``k_inflow`` (N/((m/s)(rad/s))) from the zero-thrust advance ratio.

    The blade-element/momentum thrust ``T = k_f ϖ² - k_inflow ϖ (V_c + v_i - v_h0)`` vanishes
    (``v_i → 0``) at the climb speed ``V_c0 = v_h0 + k_f ϖ / k_inflow``; with
    ``V_c0 = J0·n·D = J0 ϖ R / π`` and ``v_h0 = ϖ sqrt(k_f/(2ρA))`` this gives
    ``k_inflow = k_f / (J0 R/π - sqrt(k_f/(2ρπR²)))``, independent of ϖ.

    Parameters
    ----------
    k_f : float, N/(rad/s)²
    radius : float, m
    J0 : float
        Advance ratio ``V/(nD)`` at which the propeller's thrust crosses zero.
    rho : float, kg/m³
    """
    a = J0 * radius / math.pi - math.sqrt(k_f / (2.0 * rho * math.pi * radius**2))
    if not (a > 0):
        raise ParameterError("J0", f"{J0!r} is below the hover inflow ratio: no thrust in hover")
    return k_f / a


def equivalent_heave_drag(k_f: float, radius: float, k_inflow: float, omega: float,
                          rho: float = RHO_SEA_LEVEL) -> float:
    """Axial rotor drag ``d_z`` (N/((m/s)(rad/s))) that the inflow model amounts to at hover speed ``omega``.

    Linearising ``T = k_f ϖ² - k ϖ (V_c + v_i - v_h0)`` with ``v_i (V_c + v_i) = T/(2ρA)`` at
    ``V_c = 0``: ``dT/dV_c = -k ϖ / (2 (1 + g))``, ``g = k ϖ / (4 ρ A v_h)``; divided by ϖ.
    """
    A = math.pi * radius**2
    v_h = omega * math.sqrt(k_f / (2.0 * rho * A))
    g = k_inflow * omega / (4.0 * rho * A * v_h)
    return k_inflow / (2.0 * (1.0 + g))


def _num(name: str, v, lo: float = 0.0, strict: bool = False) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"AeroParams.{name}", f"must be a real number, got {v!r}") from None
    if not math.isfinite(x) or (x <= lo if strict else x < lo):
        raise ParameterError(f"AeroParams.{name}", f"must be finite and {'>' if strict else '>='} {lo}, "
                                                   f"got {v!r}")
    return x


@dataclass(frozen=True)
class AeroParams:
    """The plant's aerodynamics (validated on creation; a bad value raises ParameterError naming it).

    Parameters
    ----------
    name : str
    rho : float
        Air density (kg/m³), > 0.
    rotor_drag : 3 floats
        ``(d_x, d_y, d_z)`` per rotor, N/((m/s)(rad/s)), >= 0: ``f_i = -ϖ_i diag(d) v_hub_i``.
    cd_area : float
        Body drag area ``C_D·A_ref`` (m²), >= 0.
    k_inflow : float
        Blade-element thrust sensitivity to inflow (N/((m/s)(rad/s))), >= 0; 0 keeps
        ``T = k_f ϖ²`` at every airspeed (induced velocity and power are still computed).
    inflow_torque : bool
        Rotor reaction torque follows the induced + climb power (``ΔQ = ΔP_a/ϖ``).
    motor : MotorPowerModel
        Electrical power from aerodynamic power.
    source : str
        Where each number comes from.
    """

    name: str = "custom"
    rho: float = RHO_SEA_LEVEL
    rotor_drag: tuple[float, float, float] = (D_XY_ROTOR_DEFAULT, D_XY_ROTOR_DEFAULT, 0.0)
    cd_area: float = CD_AREA_BODY_DEFAULT
    k_inflow: float = K_INFLOW_DEFAULT
    inflow_torque: bool = True
    motor: MotorPowerModel = field(default_factory=MotorPowerModel)
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rho", _num("rho", self.rho, 0.0, strict=True))
        try:
            d = tuple(float(x) for x in self.rotor_drag)
        except (TypeError, ValueError):
            raise ParameterError("AeroParams.rotor_drag",
                                 f"must be 3 numbers, got {self.rotor_drag!r}") from None
        if len(d) != 3 or not all(math.isfinite(x) and x >= 0 for x in d):
            raise ParameterError("AeroParams.rotor_drag",
                                 f"must be 3 finite values >= 0 (drag dissipates), got {self.rotor_drag!r}")
        object.__setattr__(self, "rotor_drag", d)
        object.__setattr__(self, "cd_area", _num("cd_area", self.cd_area))
        object.__setattr__(self, "k_inflow", _num("k_inflow", self.k_inflow))
        if not isinstance(self.inflow_torque, bool):
            raise ParameterError("AeroParams.inflow_torque", f"must be a bool, got {self.inflow_torque!r}")
        if not isinstance(self.motor, MotorPowerModel):
            raise ParameterError("AeroParams.motor", f"must be a MotorPowerModel, got {self.motor!r}")

    def to_dict(self) -> dict:
        """Plain-dict form (JSON/TOML friendly)."""
        return {
            "name": self.name, "rho": self.rho, "rotor_drag": list(self.rotor_drag),
            "cd_area": self.cd_area, "k_inflow": self.k_inflow, "inflow_torque": self.inflow_torque,
            "motor": {"eta_prop": self.motor.eta_prop, "eta_motor": self.motor.eta_motor,
                      "p_idle": self.motor.p_idle},
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: dict) -> AeroParams:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming them."""
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ParameterError("AeroParams", f"unknown field(s) {sorted(unknown)}")
        d = dict(d)
        if "motor" in d and isinstance(d["motor"], dict):
            try:
                d["motor"] = MotorPowerModel(**d["motor"])
            except (TypeError, ValueError) as e:
                raise ParameterError("AeroParams.motor", str(e)) from None
        return cls(**d)


AERO_PRESETS: dict[str, AeroParams] = {
    "seed": AeroParams(
        name="seed",
        rotor_drag=(D_XY_ROTOR_DEFAULT, D_XY_ROTOR_DEFAULT, 0.0),
        cd_area=CD_AREA_BODY_DEFAULT,
        k_inflow=K_INFLOW_DEFAULT,
        motor=MotorPowerModel(eta_prop=0.55, eta_motor=0.75, p_idle=0.5),
        source=(
            "rotor drag 8.06428e-5: RotorS Hummingbird rotor_drag_coefficient (0.68 kg, R = 0.1 m); "
            "C_D·A = 0.01 m²: ~0.1 m x 0.1 m hub and battery, C_D ~ 1; k_inflow 5.29e-4: blade element "
            "rho·A·R·sigma·a/4 with sigma = 0.10, a = 5.5 (zero thrust at J0 = 0.60, 8x4.5 in props); "
            "motor: figure of merit 0.55, motor+ESC 0.75, 0.5 W idle -> ~50 W hover (~20 min on 20 Wh)."
        ),
    ),
    "small": AeroParams(
        name="small",
        rotor_drag=(9.1785e-7, 9.1785e-7, 0.0),
        cd_area=5e-4,
        k_inflow=k_inflow_from_zero_thrust(2.88e-8, 0.0231, J0=0.55),
        motor=MotorPowerModel(eta_prop=0.40, eta_motor=0.40, p_idle=0.05),
        source=(
            "Crazyflie 2.x. Rotor drag 9.1785e-7: Förster 2015 (ETH), identified K_aero,xy with the sum of "
            "rotor speeds in rad/s (its K_aero,z = 10.311e-7 is replaced by the inflow model); "
            "C_D·A = 5e-4 m²: PCB, battery and motors ~ 0.045 m x 0.012 m frontal, C_D ~ 1; "
            "k_inflow from J0 = 0.55 (45 mm props, P/D ~ 0.5, assumed); motor: coreless brushed motors, "
            "FM 0.40 x motor 0.40, 0.05 W idle -> ~7 W hover, i.e. ~7 min on the 0.9 Wh battery."
        ),
    ),
    "large": AeroParams(
        name="large",
        rotor_drag=(D_XY_ROTOR_DEFAULT, D_XY_ROTOR_DEFAULT, 0.0),
        cd_area=0.02,
        k_inflow=k_inflow_from_zero_thrust(5.84e-6, 0.12, J0=0.52),
        motor=MotorPowerModel(eta_prop=0.60, eta_motor=0.80, p_idle=1.0),
        source=(
            "3DR Iris. Rotor drag 8.06428e-5: PX4 SITL iris.sdf rotorDragCoefficient; C_D·A = 0.02 m²: "
            "~0.2 m x 0.1 m body with legs and GPS mast, C_D ~ 1; k_inflow from J0 = 0.52 (10x4.7 in "
            "props, P/D 0.47); motor: FM 0.60, motor+ESC 0.80, 1 W idle -> ~180 W hover, ~15 min on the "
            "5.1 Ah 3S pack."
        ),
    ),
    "heavy": AeroParams(
        name="heavy",
        rotor_drag=(ROTOR_DRAG_TILT_CONSTANT * 1.6e-5 / 0.19,) * 2 + (0.0,),
        cd_area=0.04,
        k_inflow=k_inflow_from_zero_thrust(1.6e-5, 0.19, J0=0.40),
        motor=MotorPowerModel(eta_prop=0.65, eta_motor=0.85, p_idle=1.0),
        source=(
            "representative 680 mm hexacopter (no airframe data). Rotor drag 1.22e-4: thrust-tilt scaling "
            "d = 1.448·k_f/R from the seed preset; C_D·A = 0.04 m²: ~0.25 m x 0.2 m body, landing gear "
            "and payload, C_D ~ 0.8; k_inflow from J0 = 0.40 (15x5.5 in props, P/D 0.37); motor: FM 0.65, "
            "motor+ESC 0.85, 1 W idle -> ~180 W hover."
        ),
    ),
}


def aero_preset(name: str) -> AeroParams:
    """The aerodynamic preset of a vehicle preset (``seed``, ``small``, ``large``, ``heavy``)."""
    try:
        return AERO_PRESETS[name]
    except KeyError:
        raise ParameterError("aero", f"no aerodynamic preset for {name!r}; known: {', '.join(AERO_PRESETS)}"
                             ) from None
