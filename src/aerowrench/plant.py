"""The plant interface: what the simulation harness needs of a simulator.

A plant integrates the true vehicle between control steps and reports the
truth at the start of each step. The built-in one is
:class:`aerowrench.dynamics.RigidBodyPlant`; any other simulator (MuJoCo,
say) implements the same methods and can be passed to
:func:`aerowrench.simulation.simulate`.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from .vehicle import VehicleParams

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
    """

    x: np.ndarray
    omega: np.ndarray
    acc_B: np.ndarray
    f_ext_W: np.ndarray
    m_ext_B: np.ndarray
    f_contact_W: np.ndarray
    m_contact_B: np.ndarray


class Plant(Protocol):
    """What a simulator must offer the harness.

    Disturbance arrays follow :mod:`aerowrench.dynamics`: ``F_W``, ``F_B``
    (S, D, 3) N at body points ``P_B`` (D, 3) m, ``M_B`` (S, 3) N·m, one
    sample per physics step of the coming control period.
    """

    name: str
    params: VehicleParams
    dt: float

    def reset(self, x0: np.ndarray, omega0: np.ndarray) -> None:
        """Start from state ``x0`` (13,) with rotor speeds ``omega0`` (n,)."""

    def observe(self, F_W, F_B, P_B, M_B, contact_mask, M_contact_B) -> PlantTruth:
        """Truth now, with the disturbance sample of this instant ((D, 3), (D, 3), (3,))."""

    def step(self, omega_cmd, F_W, F_B, P_B, M_B, record: bool = False):
        """Advance one control period (S physics steps) holding ``omega_cmd`` (n,) rad/s."""
