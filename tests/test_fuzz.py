"""Every file loader refuses bad input with the package's own errors, naming the file and the field.

Two kinds of test: the damaged inputs that once escaped as ``TypeError``, ``UnicodeDecodeError``,
``RecursionError``, ``KeyError`` or ran for minutes (each now a named, clean error), and seeded
mutation fuzzing (the mutators of ``benchmarks/fuzz.py``, a fixed number of cases per loader) plus
derandomised hypothesis tests. ``benchmarks/fuzz.py`` runs the same mutators on 10,000+ cases.
"""

from __future__ import annotations

import importlib.util
import io
import math
import os
import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerowrench.aero.model import EstimatorAeroModel
from aerowrench.errors import AerowrenchError, LogError, ParameterError, ScenarioError
from aerowrench.experiments.scenarios import (
    MAX_NAME_CHARS,
    MAX_STEPS,
    list_scenarios,
    load_scenario,
    models_dir,
)
from aerowrench.io.identify import read_vehicle_file, write_vehicle_file
from aerowrench.io.tabular import MAX_MEDIAN_DT_S, MIN_MEDIAN_DT_S, log_to_frame, read_table, write_table
from aerowrench.io.ulog import read_ulog
from aerowrench.vehicle import SEED, VehicleParams

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO.parent / "shared" / "data" / "sample_px4_events.ulg"


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("aerowrench_fuzz_bench", REPO / "benchmarks" / "fuzz.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


FUZZ = _fuzz_module()


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    return FUZZ.Sources.build(tmp_path_factory.mktemp("fuzz_src"))


@pytest.fixture
def vehicle_text(tmp_path):
    return write_vehicle_file(SEED, tmp_path / "seed.toml").read_text(encoding="utf-8")


def _scenario_text() -> str:
    return (list_scenarios()[0].parent / "exp1_wind_hover.toml").read_text(encoding="utf-8")


# ----------------------------------------------------------------------------- vehicle files
@pytest.mark.parametrize("fld", ["mass", "k_f", "k_m", "rotor_radius", "omega_max", "omega_min", "g",
                                 "tau_motor_up", "tau_motor_down"])
def test_vehicle_string_for_a_number_names_file_and_field(tmp_path, vehicle_text, fld):
    p = tmp_path / "v.toml"
    p.write_text(re.sub(rf"^{fld} = .*$", f"{fld} = 'abc'", vehicle_text, flags=re.M), encoding="utf-8")
    with pytest.raises(ParameterError) as ei:
        read_vehicle_file(p)
    assert str(p) in str(ei.value)
    assert f"VehicleParams.{fld}: must be a number" in str(ei.value)
    assert "'abc'" in str(ei.value)


@pytest.mark.parametrize("value, fld", [
    ("[[1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]", "inertia"),
    ("5", "inertia"),
    ('[["a", 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]', "inertia"),
])
def test_vehicle_ragged_or_scalar_inertia(tmp_path, vehicle_text, value, fld):
    p = tmp_path / "v.toml"
    p.write_text(re.sub(r"^inertia = .*$", f"inertia = {value}", vehicle_text, flags=re.M), encoding="utf-8")
    with pytest.raises(ParameterError, match=f"VehicleParams.{fld}"):
        read_vehicle_file(p)


def test_vehicle_params_direct_construction_refuses_strings_and_ragged_rows():
    d = SEED.to_dict()
    with pytest.raises(ParameterError, match="VehicleParams.mass: must be a number"):
        VehicleParams(**{**d, "mass": "abc", "inertia": SEED.inertia, "rotor_positions": SEED.rotor_positions,
                         "rotor_spin": SEED.rotor_spin})
    with pytest.raises(ParameterError, match="VehicleParams.inertia"):
        VehicleParams(**{**d, "inertia": ((1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
                         "rotor_positions": SEED.rotor_positions, "rotor_spin": SEED.rotor_spin})
    with pytest.raises(ParameterError, match="VehicleParams.name"):
        VehicleParams.from_dict({**d, "name": 5})


def _encodings(text: str) -> dict[str, bytes]:
    return {
        "binary": bytes(range(256)) * 4,
        "latin-1": (text + "\n# caf\u00e9 \u00b5\n").encode("latin-1", errors="replace"),
        "utf-16": text.encode("utf-16"),
        "utf-16-le": text.encode("utf-16-le"),
        "nested lists": b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n",
        "nested tables": b"x = " + b"{a = " * 3000 + b"1" + b"}" * 3000 + b"\n",
    }


@pytest.mark.parametrize("kind", list(_encodings("")))
def test_vehicle_file_binary_reencoded_or_nested(tmp_path, vehicle_text, kind):
    p = tmp_path / "v.toml"
    p.write_bytes(_encodings(vehicle_text)[kind])
    with pytest.raises(ParameterError) as ei:
        read_vehicle_file(p)
    assert str(ei.value).startswith(f"{p}: ")
    assert re.search(r"UTF-8|nested too deeply|binary", str(ei.value))


@pytest.mark.parametrize("kind", list(_encodings("")))
def test_scenario_file_binary_reencoded_or_nested(tmp_path, kind):
    p = tmp_path / "s.toml"
    p.write_bytes(_encodings(_scenario_text())[kind])
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    assert str(ei.value).startswith(f"{p}: ")
    assert re.search(r"UTF-8|nested too deeply|binary", str(ei.value))


def test_utf8_with_bom_is_read(tmp_path):
    p = tmp_path / "s.toml"
    p.write_bytes(_scenario_text().encode("utf-8-sig"))
    assert load_scenario(p).name == "exp1_wind_hover"


# ---------------------------------------------------------------------------- scenario limits
@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "'abc'", "true"])
def test_trajectory_yaw_not_finite(tmp_path, value):
    p = tmp_path / "s.toml"
    p.write_text(_scenario_text().replace('type = "hover"', f'type = "hover"\nyaw = {value}'),
                 encoding="utf-8")
    with pytest.raises(ScenarioError, match="trajectory") as ei:
        load_scenario(p)
    assert str(p) in str(ei.value)


def test_scenario_name_length_limit(tmp_path):
    text = _scenario_text()
    p = tmp_path / "s.toml"
    p.write_text(text.replace('name = "exp1_wind_hover"', f'name = "{"n" * MAX_NAME_CHARS}"'),
                 encoding="utf-8")
    assert len(load_scenario(p).name) == MAX_NAME_CHARS
    p.write_text(text.replace('name = "exp1_wind_hover"', f'name = "{"n" * (MAX_NAME_CHARS + 1)}"'),
                 encoding="utf-8")
    with pytest.raises(ScenarioError, match=rf"name: String should have at most {MAX_NAME_CHARS} characters"):
        load_scenario(p)


def test_scenario_file_size_limit_refuses_a_1MB_name_at_once(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(_scenario_text().replace('name = "exp1_wind_hover"', f'name = "{"n" * 1_000_000}"'),
                 encoding="utf-8")
    with pytest.raises(ScenarioError,
                       match=r"bytes is too large for a scenario file \(limit 1,000,000 bytes\)"):
        load_scenario(p)


def test_vehicle_file_size_limit(tmp_path, vehicle_text):
    p = tmp_path / "v.toml"
    p.write_text(vehicle_text + "# " + "x" * 1_000_000 + "\n", encoding="utf-8")
    with pytest.raises(ParameterError, match="too large for a vehicle file"):
        read_vehicle_file(p)


def test_scenario_step_count_limit(tmp_path):
    text = _scenario_text().replace("duration = 20.0", "duration = 3600.0").replace(
        "[sim]", "[sim]\ndt_physics = 1e-5\ndt_control = 1e-3")
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"3\.6e\+08 physics steps; at most 1e\+08"):
        load_scenario(p)
    # exactly at the limit is accepted
    p.write_text(text.replace("duration = 3600.0", f"duration = {MAX_STEPS * 1e-5}"), encoding="utf-8")
    assert load_scenario(p).sim.duration == pytest.approx(1000.0)


def test_scenario_vehicle_file_errors_name_both_files(tmp_path, vehicle_text):
    v = tmp_path / "v.toml"
    v.write_text(re.sub(r"^mass = .*$", "mass = 'abc'", vehicle_text, flags=re.M), encoding="utf-8")
    s = tmp_path / "s.toml"
    s.write_text(_scenario_text().replace('preset = "seed"', f'file = "{v}"'), encoding="utf-8")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(s)
    assert str(s) in str(ei.value) and str(v) in str(ei.value) and "VehicleParams.mass" in str(ei.value)


# ------------------------------------------------------------------------------------ logs
@pytest.fixture(scope="module")
def frame():
    return log_to_frame(FUZZ.synthetic_log())


@pytest.mark.parametrize("scale, ok", [(1e-9, False), (1e-3, False), (0.01, True), (1.0, True),
                                       (100.0, True), (200.0, False)])
def test_csv_time_step_limits(tmp_path, frame, scale, ok):
    """Median step 1e-11 s (the log once ground through for minutes) and 1e-5 s are refused, like 2 s;
    1e-4 s to 1 s (10 kHz to 1 Hz, both limits included) are read."""
    df = frame.copy()
    df["t"] = df["t"] * scale  # the frame's steps are 0.01 s
    p = write_table(df, tmp_path / "log.csv")
    step = 0.01 * scale
    if ok:
        assert MIN_MEDIAN_DT_S <= step * (1 + 1e-12) and step <= MAX_MEDIAN_DT_S * (1 + 1e-12)
        assert len(read_table(p)) == len(df)
    else:
        with pytest.raises(LogError, match=rf"{re.escape(str(p))}: column t has a median step of"):
            read_table(p)


def test_bit_flipped_ulog_is_a_log_error(tmp_path, monkeypatch):
    """Any failure inside the reader (here pyulog's KeyError 'timestamp' of a flipped field name) is a
    LogError naming the file."""
    if not SAMPLE.is_file():
        pytest.skip("sample log not present")
    import pyulog

    class Broken:
        def __init__(self, *a, **k):
            raise KeyError("timestamp")

    monkeypatch.setattr(pyulog, "ULog", Broken)
    p = tmp_path / "flipped.ulg"
    p.write_bytes(SAMPLE.read_bytes())
    with pytest.raises(LogError, match=rf"{re.escape(str(p))}: .*KeyError: 'timestamp'"):
        read_ulog(p)


def test_ulog_topic_table_failure_is_a_log_error(tmp_path, monkeypatch):
    """A failure after parsing (a damaged field the checks do not foresee) is a LogError too."""
    if not SAMPLE.is_file():
        pytest.skip("sample log not present")
    import aerowrench.io.ulog as ulog_mod

    def broken(*a, **k):
        raise IndexError("index 0 is out of bounds")

    monkeypatch.setattr(ulog_mod, "_esc_map", broken)
    with pytest.raises(LogError, match=r"corrupt or unsupported ULog content \(IndexError"):
        read_ulog(SAMPLE)


def test_damaged_compressed_model_is_a_log_error(tmp_path):
    """A model archive whose deflate stream is damaged (zlib.error, not OSError/ValueError)."""
    src = sorted(models_dir().glob("*.aero.npz"))[0]
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    raw = bytearray(buf.getvalue())
    with zipfile.ZipFile(io.BytesIO(bytes(raw))) as zf:
        info = zf.getinfo("header.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for k in range(start + 5, start + 25):
        raw[k] ^= 0xFF
    p = tmp_path / "m.aero.npz"
    p.write_bytes(bytes(raw))
    with pytest.raises(LogError, match=re.escape(str(p))):
        EstimatorAeroModel.load(p)


@pytest.mark.parametrize("loader", ["scenario", "find_scenario", "vehicle", "table", "ulog", "aero"])
@pytest.mark.parametrize("name", ["n" * 300, "a\x00b", "DIR", "nosuch", "FIFO"])
def test_unreadable_paths_are_clean_errors(tmp_path, loader, name):
    """A name too long for the file system, a NUL byte, a folder, a missing file, a FIFO (which must
    not be opened: reading it would block)."""
    from aerowrench.experiments.scenarios import find_scenario

    ext = {"scenario": ".toml", "find_scenario": "", "vehicle": ".toml", "table": ".csv", "ulog": ".ulg",
           "aero": ".npz"}[loader]
    path = str(tmp_path) if name == "DIR" else str(tmp_path / (name + ext))
    if name == "DIR" and loader in ("table", "ulog"):
        path = str(tmp_path.rename(tmp_path.with_name(tmp_path.name + ext)))
    if name == "FIFO":
        if loader == "find_scenario":
            path += ".toml"
        os.mkfifo(path)
    fn = {"scenario": load_scenario, "find_scenario": lambda p: load_scenario(find_scenario(p)),
          "vehicle": read_vehicle_file, "table": read_table, "ulog": read_ulog,
          "aero": EstimatorAeroModel.load}[loader]
    with pytest.raises(AerowrenchError):
        fn(path)


# ---------------------------------------------------------------------------- seeded mutation
_COUNTS = {"vehicle": 150, "scenario": 150, "csv": 60, "parquet": 40, "ulog": 20, "aero": 100}


@pytest.mark.parametrize("cls", list(_COUNTS))
def test_seeded_mutants_give_only_clean_errors(tmp_path, sources, cls):
    """A fixed set of mutants per loader (seed 20251216): each is accepted or refused with the package's
    own error naming the file; none raises anything else or runs past 20 s."""
    if cls == "ulog" and sources.ulog is None:
        pytest.skip("sample log not present")
    outcomes = {}
    bad = []
    for i in range(_COUNTS[cls]):
        case = FUZZ.make_case(sources, cls, i, 20251216)
        res = FUZZ.run_case(case, tmp_path / f"{cls}_{i}", timeout=20.0)
        outcomes[res.outcome] = outcomes.get(res.outcome, 0) + 1
        if res.outcome not in ("ok", "clean"):
            bad.append((i, res.outcome, res.detail))
    assert bad == []
    assert outcomes.get("clean", 0) >= 0.5 * _COUNTS[cls]  # the mutants do reach the checks


# ---------------------------------------------------------------------------------- hypothesis
_ANY = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.lists(st.one_of(st.floats(), st.text(max_size=3)), max_size=4), max_size=5),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


@settings(max_examples=120, deadline=None, derandomize=True)
@given(fields=st.dictionaries(st.sampled_from(sorted(VehicleParams.__dataclass_fields__) + ["nosuch"]),
                              _ANY, max_size=4))
def test_vehicle_from_dict_only_parameter_errors(fields):
    d = {**SEED.to_dict(), **fields}
    try:
        v = VehicleParams.from_dict(d)
    except ParameterError as e:
        assert str(e).startswith("VehicleParams")
    else:
        assert v.mass > 0 and math.isfinite(v.mass)


_SIM_KEYS = ["duration", "dt_physics", "dt_control", "seed", "estimator", "sensors", "k_f", "k_m",
             "compensate"]


@settings(max_examples=150, deadline=None, derandomize=True)
@given(sim=st.dictionaries(st.sampled_from(_SIM_KEYS), _ANY, max_size=3),
       traj=st.dictionaries(st.sampled_from(["type", "yaw", "position", "radius", "omega", "nosuch"]), _ANY,
                            max_size=2),
       name=st.one_of(st.none(), st.text(max_size=300)))
def test_scenario_values_only_scenario_errors(tmp_path_factory, sim, traj, name):
    from aerowrench.experiments.scenarios import Scenario

    doc = {"sim": {"duration": 1.0, **sim}, "trajectory": {"type": "hover", **traj}}
    if name is not None:
        doc["name"] = name
    p = tmp_path_factory.mktemp("hyp") / "s.toml"
    try:
        p.write_text(FUZZ.to_toml(doc), encoding="utf-8")
    except UnicodeEncodeError:  # lone surrogates: not text a file can hold
        return
    try:
        sc = load_scenario(p)
    except ScenarioError as e:
        assert str(p) in str(e)
    else:
        assert isinstance(sc, Scenario) and 1 <= len(sc.name) <= MAX_NAME_CHARS


@settings(max_examples=60, deadline=None, derandomize=True)
@given(t=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=80))
def test_log_time_column_only_log_errors(frame, t):
    from aerowrench.io.tabular import log_from_frame

    df = frame.iloc[: len(t)].copy()
    df["t"] = t
    try:
        log = log_from_frame(df, source="<fuzz>")
    except AerowrenchError as e:
        assert isinstance(e, LogError | ParameterError)
    else:
        d = np.diff(log.t)
        assert np.all(d > 0)
        assert len(d) == 0 or MIN_MEDIAN_DT_S * 0.999 <= np.median(d) <= MAX_MEDIAN_DT_S * 1.001
