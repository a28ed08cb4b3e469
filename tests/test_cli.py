"""The command line: outputs of a run, and bad input giving clear errors with a non-zero exit."""

import json
import subprocess
import sys

import pandas as pd

from aerowrench.cli import main

RUN = [sys.executable, "-m", "aerowrench.cli"]


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "exp1_wind_hover" in out and "hybrid" in out


def test_run_writes_log_metrics_figures(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "exp6_impulse_hover", "--out", str(out), "--estimator", "momentum",
                 "--seed", "3", "--format", "csv"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["estimator"] == "momentum" and m["seed"] == 3
    log = pd.read_csv(out / "log.csv")
    assert len(log) == 1500 and "det_chi2_flag" in log.columns
    for f in ("tracking", "wrench", "detection", "path3d"):
        assert (out / f"{f}.png").stat().st_size > 10_000
    assert [p.name for p in out.glob(".*")] == [".aerowrench-output.json"], "no temporary files left"


def test_unknown_estimator_exits_2_with_one_line():
    r = subprocess.run(RUN + ["run", "exp1_wind_hover", "--estimator", "hybird"], capture_output=True,
                       text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("aerowrench: error: argument --estimator: ")
    assert "'hybird'" in r.stderr and "did you mean 'hybrid'?" in r.stderr


def test_bad_seed_in_a_subprocess_is_one_line():
    r = subprocess.run(RUN + ["run", "steady_wind_random", "--seed", "-1"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == ("aerowrench: error: argument --seed: must be >= 0, got '-1' "
                        "(see 'aerowrench run --help')\n")


def test_malformed_scenario_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[sim]\nduration = "long"\n')
    r = subprocess.run(RUN + ["run", str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "sim.duration" in r.stderr
    assert not (tmp_path / "o").exists(), "nothing written for a bad scenario"


def test_invalid_preset_value_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[vehicle]\npreset = "seed"\nmass = 0.0\n')
    r = subprocess.run(RUN + ["run", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "vehicle.mass" in r.stderr


def test_unknown_scenario_exits_2():
    r = subprocess.run(RUN + ["run", "no_such_thing"], capture_output=True, text=True)
    assert r.returncode == 2 and "no scenario" in r.stderr and r.stderr.count("\n") == 1


def test_physics_log_has_every_physics_step(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "exp6_impulse_hover", "--out", str(out), "--physics-log", "--no-figures"]) == 0
    phys = pd.read_parquet(out / "truth_physics.parquet")
    assert len(phys) == 15000, "15 s at 1 kHz"
    # the half-sine push of 3 N peaks at t = 5.05 s
    k = int((phys.t - 5.05).abs().idxmin())
    assert abs(phys.true_f_ext_W_y[k] - 3.0) < 1e-9


def test_help_imports_nothing_heavy():
    """Building the parser (``aerowrench --help``) loads none of the heavy libraries: start-up stays at
    the interpreter's own cost (0.2 s measured, against 3 s when the parser imported the estimators)."""
    import subprocess
    import sys

    code = ("import sys\nfrom aerowrench.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n"
            "    pass\nheavy = {'pandas', 'numba', 'scipy', 'matplotlib', 'pyarrow', 'pyulog', 'pymavlink',"
            " 'pydantic'}\nprint(sorted(heavy & {m.split('.')[0] for m in sys.modules}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip().splitlines()[-1] == "[]"
