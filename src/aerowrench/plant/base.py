"""The plant interface: what the simulation harness needs of a simulator.

A plant integrates the true vehicle between control steps and reports the
truth at the start of each step. The built-in one is
:class:`aerowrench.plant.dynamics.RigidBodyPlant`; any other simulator (MuJoCo,
say) implements the same methods and can be passed to
:func:`aerowrench.sim.harness.simulate`.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from ..vehicle import VehicleParams

__all__ = ["Plant", "PlantTruth"]


class PlantTruth(NamedTuple):
    """Ground truth at one instant.

    Attributes
    ----------
    x : (13,) state ``(p_W m, v_W m/s, q_WB (w, x, y, z), w_B rad/s)``
    omega : (n,) rotor speeds (rad/s)
    acc_B : (3,) specific force at the CoM, body frame (m/s²) -- what an ideal
        accelerometer reads
    f_ext_W : (3,) total external force, world (N)
    m_ext_B : (3,) total external torque about the CoM, body (N·m)
    f_contact_W, m_contact_B : (3,) the contact part of the above
    contact_point_B : (3,) or None
        Where the contact acts, body FRD (m), for plants that know it (MuJoCo:
        the normal-force-weighted mean of its contact points); None without
        contact or where the plant does not say (the built-in plant: the
        harness then takes the point of the active contact disturbances).

    Optional (None where the plant has no aerodynamic model):

    f_aero_W : (3,) aerodynamic part of ``f_ext_W``, world (N): what the air does beyond the
        nominal rotor thrust ``k_f ϖ²`` (rotor drag, body drag, thrust change with inflow)
    m_aero_B : (3,) aerodynamic part of ``m_ext_B``, body (N·m)
    wind_W : (3,) wind velocity at the vehicle, world NED (m/s)
    thrust : (n,) rotor thrusts (N)
    v_induced : (n,) rotor induced velocities (m/s)
    aero_power : (n,) ideal aerodynamic power per rotor ``T_i (v_i + V_c,i)`` (W)
    power : (n,) electrical power per rotor from the motor model (W)
    """

    x: np.ndarray
    omega: np.ndarray
    acc_B: np.ndarray
    f_ext_W: np.ndarray
    m_ext_B: np.ndarray
    f_contact_W: np.ndarray
    m_contact_B: np.ndarray
    contact_point_B: np.ndarray | None = None
    f_aero_W: np.ndarray | None = None
    m_aero_B: np.ndarray | None = None
    wind_W: np.ndarray | None = None
    thrust: np.ndarray | None = None
    v_induced: np.ndarray | None = None
    aero_power: np.ndarray | None = None
    power: np.ndarray | None = None


class Plant(Protocol):
    """What a simulator must offer the harness.

    Disturbance arrays follow :mod:`aerowrench.plant.dynamics`: ``F_W``, ``F_B``
    (S, D, 3) N at body points ``P_B`` (D, 3) m, ``M_B`` (S, 3) N·m, one
    sample per physics step of the coming control period.

    Wind: the harness passes ``wind_W=`` (the sample now (3,) to ``observe``, one
    sample per physics step (S, 3) to ``step``, m/s world NED) only when a wind
    field is given, so a plant without aerodynamics need not accept it.
    """

    name: str
    params: VehicleParams
    dt: float

    def reset(self, x0: np.ndarray, omega0: np.ndarray) -> None:
        """Start from state ``x0`` (13,) with rotor speeds ``omega0`` (n,)."""

    def observe(self, F_W, F_B, P_B, M_B, contact_mask, M_contact_B, **wind) -> PlantTruth:
        """Truth now, with the disturbance sample of this instant ((D, 3), (D, 3), (3,))."""

    def step(self, omega_cmd, F_W, F_B, P_B, M_B, record: bool = False, **wind):
        """Advance one control period (S physics steps) holding ``omega_cmd`` (n,) rad/s."""
