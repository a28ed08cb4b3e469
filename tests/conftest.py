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


#: the files that go first, in this order: the installed-wheel tests (a fresh venv that compiles its own
#: kernels: minutes on one worker) and the compiled closed loop's (it compiles the checkout's closed loop
#: at once, so that the other workers load it from numba's cache instead of compiling it beside it)
FIRST = ("tests/test_install.py", "tests/sim/test_compiled_loop.py")


def pytest_collection_modifyitems(config, items):
    """The order the workers take the files in (``--dist loadfile --no-loadscope-reorder``): the files of
    ``FIRST``, then the others by their number of tests, the largest first (what xdist's own reordering
    does), so that the long files do not come last."""
    files: dict[str, list] = {}
    for item in items:
        files.setdefault(item.nodeid.split("::", 1)[0], []).append(item)
    first = [f for f in FIRST if f in files]
    rest = sorted((f for f in files if f not in first), key=lambda f: -len(files[f]))
    items[:] = [item for f in first + rest for item in files[f]]
