"""Scenario files: every shipped file loads; malformed ones give errors naming the field."""

import pytest

from aerowrench.errors import ScenarioError
from aerowrench.experiments.scenarios import list_scenarios, load_scenario

GOOD = """
name = "t"
[sim]
duration = 2.0
[trajectory]
type = "hover"
position = [0.0, 0.0, -1.0]
[[disturbance]]
type = "force"
vector = [1.0, 0.0, 0.0]
profile = [{ type = "box", start = 0.5, end = 1.0 }]
"""


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


#: every shipped scenario: (trajectory, duration s, disturbance types, wind type, wind estimation,
#: MuJoCo world, vehicle preset) -- stated here, independently of the files
SHIPPED = {
    "calm_push": ("hover", 20.0, ("force",), "constant", True, False, "seed"),
    "dryden_hover": ("hover", 60.0, (), "dryden", True, False, "seed"),
    "exp1_wind_hover": ("hover", 20.0, ("force", "torque"), None, False, False, "seed"),
    "exp2_contact_hover": ("hover", 25.0, ("force", "force"), None, False, False, "seed"),
    "exp3_physical_wind": ("hover", 25.0, ("force",), "gust", True, False, "seed"),
    "exp3_wind_contact_hover": ("hover", 25.0, ("force", "force"), None, False, False, "seed"),
    "exp4_helix_wind": ("helix", 25.0, ("force", "force", "force"), None, False, False, "seed"),
    "exp5_payload_wind": ("hover", 20.0, ("force", "torque", "payload"), None, False, False, "heavy"),
    "exp6_impulse_hover": ("hover", 15.0, ("force",), None, False, False, "seed"),
    "gust_contact": ("hover", 20.0, ("force",), "gust", True, False, "seed"),
    "lemniscate_nominal": ("lemniscate", 20.0, (), None, False, False, "large"),
    "mismatch_contact_1n": ("hover", 30.0, ("force", "force", "force"), "dryden", True, False, "seed"),
    "mujoco_cable_payload": ("hover", 15.0, (), None, False, True, "seed"),
    "mujoco_pole_touch": ("waypoints", 16.0, (), None, False, True, "seed"),
    "mujoco_rod_push": ("hover", 16.0, (), None, False, True, "seed"),
    "mujoco_wall_contact": ("waypoints", 17.0, (), None, False, True, "seed"),
    "mujoco_wall_wind": ("waypoints", 17.0, (), "constant", True, True, "seed"),
    "steady_wind_random": ("hover", 10.0, (), "constant", True, False, "seed"),
    "steady_wind_manoeuvre": ("circle", 30.0, (), "constant", True, False, "seed"),
    "turbulence_manoeuvre": ("circle", 30.0, (), "dryden", True, False, "seed"),
    "sweep_contact_turbulence": ("hover", 15.0, ("force",), "dryden", True, False, "seed"),
    "sweep_quiet_turbulence": ("hover", 60.0, (), "dryden", True, False, "seed"),
    "tether_small": ("hover", 12.0, ("force",), None, False, False, "small"),
    "tether_wind": ("hover", 20.0, ("force",), "constant", True, False, "seed"),
    "wind_push_5ms": ("hover", 20.0, ("force",), "constant", True, False, "seed"),
    "wind_push_com": ("hover", 20.0, ("force",), "constant", True, False, "seed"),
}


def test_shipped_scenario_list():
    assert [p.stem for p in list_scenarios()] == sorted(SHIPPED)


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.description, "shown by 'aerowrench list'"
    traj, duration, kinds, wind, wind_est, world, preset = SHIPPED[path.stem]
    assert sc.trajectory.type == traj
    assert sc.sim.duration == duration
    assert tuple(d.type for d in sc.disturbance) == kinds
    assert (sc.wind.type if sc.wind else None) == wind
    assert (sc.wind_estimation is not None, sc.world is not None) == (wind_est, world)
    assert sc.vehicle.preset == preset
    assert len(sc.build_disturbances()) == len(kinds)
    assert (sc.build_wind() is None) == (wind is None)


def test_good_scenario_loads(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD))
    assert sc.sim.duration == 2.0


@pytest.mark.parametrize(
    "bad, needle",
    [
        (GOOD.replace("duration = 2.0", "duration = -2.0"), "sim.duration"),
        (GOOD.replace("duration = 2.0", 'duration = "2 s"'), "sim.duration"),
        (GOOD.replace("[sim]", "[sim]\nspeed = 3"), "sim.speed: unknown field"),
        (GOOD.replace("[sim]", "[sim]\nk_f = 1e-6"), "sim.k_f"),  # 2/K = 2e6 s
        (GOOD.replace('type = "hover"', 'type = "square"'), "trajectory"),
        (GOOD.replace('[sim]', '[sim]\nestimator = "kalman"'), "unknown estimator 'kalman'"),
        (GOOD.replace('vector = [1.0, 0.0, 0.0]', 'vector = [1.0, 0.0]'), "disturbance.0.vector"),
        (GOOD.replace('end = 1.0', 'end = 0.2'), "Box.end"),
        (GOOD.replace('name = "t"', 'name = "t"\n[vehicle]\npreset = "jumbo"'), "unknown preset 'jumbo'"),
        (GOOD.replace('name = "t"', 'name = "t"\n[vehicle]\nmass = -1.0'), "vehicle.mass"),
        (GOOD + "\n[controller]\nkp = -1.0\n", "ControllerGains.kp"),
        ("this is [not toml", "not valid TOML"),
    ],
)
def test_malformed_scenarios_name_the_field(tmp_path, bad, needle):
    with pytest.raises(ScenarioError) as e:
        load_scenario(_write(tmp_path, bad))
    assert needle in str(e.value), str(e.value)


def test_seed_changes_random_draws_reproducibly():
    sc = load_scenario([p for p in list_scenarios() if p.stem == "exp3_wind_contact_hover"][0])
    a = sc.build_disturbances()[0].vector
    assert sc.build_disturbances()[0].vector == a
    assert sc.with_seed(7).build_disturbances()[0].vector != a


def test_wind_estimation_adapt_reaches_the_observer():
    """``[wind_estimation] adapt = true`` turns on the observer's online model adaptation."""
    from aerowrench.experiments.scenarios import find_scenario, load_scenario

    sc = load_scenario(find_scenario("calm_push"))
    assert sc.build_observer().wind.params(1 / 3600).adapt is False
    on = sc.model_copy(update={"wind_estimation": sc.wind_estimation.model_copy(
        update={"adapt": True, "adapt_drag": True})})
    p = on.build_observer().wind.params(1 / 3600)
    assert p.adapt is True and p.adapt_drag is True


def test_fault_sections_reach_the_run(tmp_path):
    """``[[fault]]`` tables become the run's sensor faults: a 0.2 s gyro dropout at 100 Hz is 20 dropped
    gyro samples and nothing else; an unknown channel or a negative start names the field."""
    from aerowrench.experiments.runner import run_scenario
    from aerowrench.sensors import SensorFault

    text = GOOD + '\n[[fault]]\nchannel = "gyro"\nkind = "dropout"\nstart = 1.2\nduration = 0.2\n'
    sc = load_scenario(_write(tmp_path, text))
    assert sc.build_config().faults == (SensorFault("gyro", "dropout", 1.2, 0.2),)
    m = run_scenario(_write(tmp_path, text), None).result.metrics
    assert m["dropped_samples"]["gyro"] == 20 and sum(m["dropped_samples"].values()) == 20
    from aerowrench.experiments.sweep import run_sweep

    h = run_sweep(sc, 2, None, workers=1).summary["observer_health"]  # a sweep sums them
    assert h["dropped_samples"]["gyro"] == 40 and h["samples"] == 400 and h["invalid_samples"] > 0
    for bad, needle in (('channel = "gyro"', 'channel = "baro"'), ("start = 1.2", "start = -1.0")):
        with pytest.raises(ScenarioError, match="fault.0." + ("channel" if "baro" in needle else "start")):
            load_scenario(_write(tmp_path, text.replace(bad, needle)))
