"""Contact: deciding that the vehicle touches something, and where on its hull.

:mod:`~aerowrench.contact.detection` holds the seed paper's torque-residual detector
(:class:`SeedDetector`) and a chi-square detector whose threshold follows from a stated
false-alarm rate and the estimator's noise (:class:`Chi2Detector`, :func:`calibrate_noise`);
:mod:`~aerowrench.contact.localisation` the vehicle's collision hull, the line of action of the
estimated wrench and a particle filter for the contact point on the hull
(:class:`ContactLocaliser`, SPEC §6).
"""

from __future__ import annotations

from .detection import DETECTORS, Chi2Detector, SeedDetector, calibrate_noise
from .localisation import (
    LOCALISATION_COLUMNS,
    ContactLocaliser,
    ContactParticleFilter,
    Hull,
    VehicleGeometry,
    candidate_points,
    disturbance_contact_point,
    line_of_action,
    localisation_metrics,
    vehicle_hull,
)

__all__ = [
    # detection
    "SeedDetector",
    "Chi2Detector",
    "calibrate_noise",
    "DETECTORS",
    # localisation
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
