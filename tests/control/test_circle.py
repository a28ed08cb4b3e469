"""The ``circle`` trajectory: a circle flown for a while with smooth ramps, then a hold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerowrench.control.trajectories import Circle
from aerowrench.errors import ParameterError


def test_circle_closed_forms_and_continuity():
    c = Circle(radius=2.0, omega=1.0, duration=10.0, ramp=1.0, start=(1.0, -1.0, -3.0))
    t = np.linspace(-1.0, 12.0, 130_001)
    p, v, a, yaw = c.sample(t)
    dt = t[1] - t[0]
    # velocity and acceleration are the derivatives of the position (central differences)
    assert np.abs(np.gradient(p, dt, axis=0) - v)[1:-1].max() < 1e-6
    assert np.abs(np.gradient(v, dt, axis=0) - a)[1:-1].max() < 1e-5
    # on the circle through the start, centred 2 m south of it, at the altitude of the start
    centre = np.array([-1.0, -1.0])
    assert np.allclose(np.linalg.norm(p[:, :2] - centre, axis=1), 2.0, atol=1e-12)
    assert np.all(p[:, 2] == -3.0) and np.all(v[:, 2] == 0.0) and np.all(yaw == 0.0)
    # between the ramps: speed r ω, centripetal acceleration r ω²
    mid = (t > 1.0) & (t < 9.0)
    assert np.allclose(np.linalg.norm(v[mid], axis=1), 2.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(a[mid], axis=1), 2.0, atol=1e-12)
    # the phase reached: ω (duration - ramp); at rest at the start point before, held after
    assert c.phase(10.0)[0] == pytest.approx(9.0, abs=1e-12)
    end = np.array([1.0 + 2.0 * (math.cos(9.0) - 1.0), -1.0 + 2.0 * math.sin(9.0), -3.0])
    assert np.allclose(p[t >= 10.0], end, atol=1e-12)
    assert np.allclose(p[t <= 0.0], (1.0, -1.0, -3.0), atol=1e-12)
    assert np.all(v[(t <= 0.0) | (t >= 10.0)] == 0.0) and np.all(a[(t <= 0.0) | (t >= 10.0)] == 0.0)


@pytest.mark.parametrize("kw, field", [({"radius": -1.0}, "radius"), ({"duration": 0.0}, "duration"),
                                       ({"ramp": 6.0}, "ramp"), ({"omega": math.inf}, "omega")])
def test_bad_circle_names_the_field(kw, field):
    with pytest.raises(ParameterError, match=f"Circle.{field}"):
        Circle(**kw)
