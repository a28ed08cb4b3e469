"""Aerodynamics and wind: standalone physics for the plant and the estimators.

Conventions (SPEC §1): SI units only; world frame ``W`` is NED (z down, gravity
``+g e3``); body frame ``B`` is FRD with thrust along ``-z_B``; quaternions are
scalar-first ``(w, x, y, z)`` body->world. Names carry their frame. Every
function broadcasts over leading axes (a 3-vector is ``(..., 3)``).

Modules
-------
:mod:`aerowrench.aero.wind`
    Wind fields ``velocity_W(t)``: constant, steps, 1-cosine gust, sinusoid,
    sum, and Dryden turbulence (MIL-F-8785C low altitude).
:mod:`aerowrench.aero.rotor`
    Per-rotor momentum theory (Leishman): hover and forward-flight induced
    velocity, ideal power, thrust at fixed rotor speed with inflow
    (blade-element/momentum), electrical power model.
:mod:`aerowrench.aero.drag`
    Lumped rotor drag (blade flapping + induced drag, SPEC §5 / seed eq. 14,
    corrected), its per-hub wrench, and parasitic body drag.
:mod:`aerowrench.aero.params`
    :class:`AeroParams`, the built-in plant's aerodynamics, with one preset per
    vehicle preset and the source of every coefficient.
:mod:`aerowrench.aero.windtunnel`
    The virtual wind tunnel (closed-loop hold of the aerodynamic plant in swept
    steady winds) and the fit of the estimator's model from its data set.
:mod:`aerowrench.aero.model`
    :class:`EstimatorAeroModel`, the estimators' aerodynamic model (lumped drag +
    momentum theory, the seed's airspeed MLP), fitted in the wind tunnel; the
    fitted models of the vehicle presets ship in ``aerowrench/aero/models/``.

The names of ``windtunnel`` and ``model`` are loaded on first use (module
``__getattr__``), so that the physics above stays light for the plant: the wind
tunnel imports pandas and the controller and drives the simulation harness
(which itself imports this package).
"""

from __future__ import annotations

from .._lazy import lazy_names
from .drag import (
    A_D_DEFAULT,
    CD_AREA_BODY_DEFAULT,
    D_XY_ROTOR_DEFAULT,
    D_Z_ROTOR_DEFAULT,
    body_drag_W,
    rotor_drag_B,
    rotor_drag_per_rotor_B,
    rotor_drag_wrench_B,
    rotor_hub_velocity_B,
)
from .params import AERO_PRESETS, AeroParams, aero_preset
from .rotor import (
    K_F_DEFAULT,
    K_INFLOW_DEFAULT,
    LIFT_SLOPE_DEFAULT,
    RHO_SEA_LEVEL,
    ROTOR_AREA_DEFAULT,
    ROTOR_RADIUS_DEFAULT,
    SOLIDITY_DEFAULT,
    MotorPowerModel,
    axial_and_inplane_speed,
    hover_induced_velocity,
    hover_power,
    ideal_power,
    induced_velocity,
    inflow_thrust_gain,
    rotor_freestream_P,
    solve_induced_velocity,
    thrust_with_inflow,
)
from .wind import (
    DRYDEN_W20_KNOTS,
    ConstantWind,
    DrydenTurbulence,
    OneMinusCosineGust,
    SinusoidalWind,
    SumWind,
    WindField,
    WindSteps,
    dryden_length_scales,
    dryden_sigmas,
)

#: public name -> submodule that defines it, loaded lazily by :func:`__getattr__`
_LAZY = {
    **dict.fromkeys(("MLPAirspeed", "EstimatorAeroModel", "FORMAT", "INFLOW_NEWTON"), "model"),
    **dict.fromkeys(("TunnelConfig", "TunnelPoint", "tunnel_points", "run_tunnel", "write_dataset",
                     "read_dataset", "fit_aero", "compare_airspeed", "comparison_table",
                     "DATASET_META_KEY"), "windtunnel"),
}

__all__ = [
    # wind
    "WindField",
    "ConstantWind",
    "WindSteps",
    "OneMinusCosineGust",
    "SinusoidalWind",
    "SumWind",
    "DrydenTurbulence",
    "DRYDEN_W20_KNOTS",
    "dryden_length_scales",
    "dryden_sigmas",
    # rotor
    "RHO_SEA_LEVEL",
    "ROTOR_RADIUS_DEFAULT",
    "ROTOR_AREA_DEFAULT",
    "K_F_DEFAULT",
    "SOLIDITY_DEFAULT",
    "LIFT_SLOPE_DEFAULT",
    "K_INFLOW_DEFAULT",
    "hover_induced_velocity",
    "hover_power",
    "rotor_freestream_P",
    "axial_and_inplane_speed",
    "solve_induced_velocity",
    "induced_velocity",
    "ideal_power",
    "inflow_thrust_gain",
    "thrust_with_inflow",
    "MotorPowerModel",
    # drag
    "D_XY_ROTOR_DEFAULT",
    "D_Z_ROTOR_DEFAULT",
    "A_D_DEFAULT",
    "CD_AREA_BODY_DEFAULT",
    "rotor_drag_B",
    "rotor_hub_velocity_B",
    "rotor_drag_per_rotor_B",
    "rotor_drag_wrench_B",
    "body_drag_W",
    # plant parameters
    "AeroParams",
    "AERO_PRESETS",
    "aero_preset",
    # estimator's model and wind tunnel (lazy)
    *_LAZY,
]


__getattr__, __dir__ = lazy_names(__name__, _LAZY)
