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


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.build_disturbances() is not None


def test_good_scenario_loads(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD))
    assert sc.sim.duration == 2.0


@pytest.mark.parametrize(
    "bad, needle",
    [
        (GOOD.replace("duration = 2.0", "duration = -2.0"), "sim.duration"),
        (GOOD.replace("duration = 2.0", 'duration = "2 s"'), "sim.duration"),
        (GOOD.replace("[sim]", "[sim]\nspeed = 3"), "sim.speed: unknown field"),
        (GOOD.replace('type = "hover"', 'type = "circle"'), "trajectory"),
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
