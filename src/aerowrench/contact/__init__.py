"""Contact: deciding that the vehicle touches something, and where on its hull.

:mod:`~aerowrench.contact.detection` holds the seed paper's torque-residual detector
(:class:`SeedDetector`) and a chi-square detector whose threshold follows from a stated
false-alarm rate and the estimator's noise (:class:`Chi2Detector`, :func:`calibrate_noise`);
:mod:`~aerowrench.contact.localisation` the vehicle's collision hull, the line of action of the
estimated wrench and a particle filter for the contact point on the hull
(:class:`ContactLocaliser`, SPEC §6).
"""

from __future__ import annotations

from . import detection, localisation
from .detection import *  # noqa: F403  (re-exported: detection.__all__)
from .localisation import *  # noqa: F403  (re-exported: localisation.__all__)

__all__ = [*detection.__all__, *localisation.__all__]
