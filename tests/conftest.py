"""Suite-wide test settings.

Hypothesis runs derandomised by default (``derandomize=True``: the examples are a fixed function of
each test), so every run of the suite draws the same cases and a failure reproduces as it is. Set
``HYPOTHESIS_PROFILE=explore`` to draw fresh random examples instead (for a local search, not CI).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", derandomize=False, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
