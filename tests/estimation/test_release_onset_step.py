"""The release rule's onset step (``[wind] release_onset_step``): a contact whose estimate drifted
while the wind was held ends when the external force and torque undo the steps they rose with.

``mismatch_contact_1n`` run 3014 on a plant whose body drag is half the model's (adapting, about
4.5 m/s of wind, so the wind is held during a contact): during the first contact (1 N, 8-10 s, with
a torque about the centre of mass) the true wind moves by about 2 m/s and its vertical part falls by
1.6 m/s, the held wind does not follow, and the contact estimate loses its vertical part. At the
contact's end the external force drops by the contact's step, but not by the (drifted) estimate, so
the release rule's other tests do not fire, and the flag stayed up until 15.16 s (measured).
"""

from __future__ import annotations

import numpy as np
import pytest
from wind_runs import run_with_wind

RUN = dict(mismatch={"body_drag_scale": 0.5}, adapt=True)


def _first_flag_end(log, after: float) -> float:
    """Time from ``after`` until the fused flag is first down (s)."""
    t, flag = log.t.to_numpy(), log["det_contact_flag"].to_numpy(bool)
    k = np.flatnonzero((t >= after - 1e-9) & ~flag)
    return float(t[k[0]] - after)


@pytest.fixture(scope="module")
def runs():
    return {on: run_with_wind("mismatch_contact_1n", 3014, release_onset_step=on, **RUN).log
            for on in (False, True)}


def test_a_drifted_contact_is_released_when_its_onset_step_is_undone(runs):
    """Without the rule the first contact's flag stays up 5.16 s past its end, into the second
    contact (8.0-15.16 s, then 15.46-17.14 s and 22.0-24.18 s, measured); with it each contact is
    one stretch from its onset to at most 0.2 s past its end (8.0-10.19, 15.0-17.1, 22.0-24.17 s)."""
    off, on = runs[False], runs[True]
    assert _first_flag_end(off, 10.0) == pytest.approx(5.16, abs=1e-6)
    assert _first_flag_end(on, 10.0) == pytest.approx(0.19, abs=1e-6)
    t, flag = on.t.to_numpy(), on["det_contact_flag"].to_numpy(bool)
    edges = np.flatnonzero(np.diff(np.r_[0, flag.astype(int), 0]))
    up, down = t[edges[0::2]], t[np.minimum(edges[1::2], len(t) - 1)]
    assert len(up) == 3
    np.testing.assert_allclose(up, [8.0, 15.0, 22.0], atol=0.011)
    assert ((down > [10.0, 17.0, 24.0]) & (down <= np.array([10.0, 17.0, 24.0]) + 0.2 + 1e-9)).all()


def test_compiled_equals_the_python_loop_where_the_onset_step_releases(runs):
    py = run_with_wind("mismatch_contact_1n", 3014, compiled=False, release_onset_step=True, **RUN).log
    ref = runs[True]
    cols = [c for c in ref.columns if c.startswith(("est_", "det_"))]
    for c in cols:
        a, b = ref[c].to_numpy(), py[c].to_numpy()
        if a.dtype == bool:
            assert (a == b).all(), c
        else:
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-9, err_msg=c)
