"""Telemetry rates: rotor speed and power held between samples at their own rate."""

import dataclasses

import numpy as np

from aerowrench.sensors import PERFECT, REALISTIC, SensorModel


def test_power_and_rotor_speed_held_at_their_rate():
    sp = dataclasses.replace(REALISTIC, power_rate_hz=25.0, omega_rate_hz=50.0)
    sm = SensorModel(sp, 4, seed=1)
    z3 = np.zeros(3)
    q = np.array([1.0, 0, 0, 0])
    P, W = [], []
    for k in range(20):
        m = sm.measure(k * 0.01, 0.01, z3, z3, q, z3, z3, np.full(4, 400.0 + k), np.full(4, 50.0 + k))
        P.append(m.power[0])
        W.append(m.omega[0])
    # 25 Hz power at 100 Hz control: a new value every 4th step, held in between
    assert len(set(np.round(P, 12))) == 5 and P[0] == P[3] and P[4] != P[3]
    assert len(set(np.round(W, 12))) == 10 and W[0] == W[1] and W[2] != W[1]


def test_default_rate_samples_every_step_and_perfect_stays_perfect():
    sm = SensorModel(PERFECT, 4)
    z3 = np.zeros(3)
    q = np.array([1.0, 0, 0, 0])
    a = sm.measure(0.0, 0.01, z3, z3, q, z3, z3, np.full(4, 1.0), np.full(4, 2.0))
    b = sm.measure(0.01, 0.01, z3, z3, q, z3, z3, np.full(4, 3.0), np.full(4, 4.0))
    assert a.power[0] == 2.0 and b.power[0] == 4.0 and b.omega[0] == 3.0
    assert dataclasses.replace(PERFECT, power_rate_hz=10.0).is_perfect
