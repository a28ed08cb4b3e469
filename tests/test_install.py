"""The package as a user gets it: a wheel installed into a fresh virtual environment outside the checkout.

The wheel is built from this checkout's sources (copied to a temporary folder first, so that no
``build/`` folder or stale build output of the checkout can leak into it, and nothing is written
into the checkout), installed with ``--no-deps --no-index`` into a new venv, and the command line
is run from a working directory outside the checkout: ``--version``, ``list``, ``run``,
``reproduce`` and ``estimate`` must work from the installed package data alone (scenarios and
fitted aerodynamic models), with ``aerowrench`` imported from the new venv, not from the checkout.

The new venv sees the dependencies of the current environment through one ``.pth`` file that
names the current site-packages directory: a path line in a ``.pth`` does not execute the
``.pth`` files inside that directory, so the current environment's editable install of
aerowrench is not loaded. Slow (about two minutes: ``reproduce`` runs every paper experiment
twice), but it runs by default.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "src" / "aerowrench"
SAMPLE_ULOG = REPO.parent / "shared" / "data" / "sample_px4_events.ulg"
# the version pyproject.toml takes from the package (tool.setuptools.dynamic), read without importing it
assert tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["dynamic"]["version"] == {
    "attr": "aerowrench.__version__"}
VERSION = re.search(r'^__version__ = "([^"]+)"', (REPO / "src" / "aerowrench" / "__init__.py").read_text(),
                    re.M)[1]

SCENARIOS = sorted(p.name for p in (PKG / "experiments" / "scenarios").glob("*.toml"))
MODELS = sorted(p.name for p in (PKG / "aero" / "models").iterdir() if p.is_file())
#: top-level modules that moved into subpackages: the wheel must not carry them
OLD_MODULES = ("plant", "dynamics", "mujoco_plant", "disturbances", "aeromodel", "windtunnel", "control",
               "trajectories", "estimation", "wind_estimation", "detection", "localisation", "simulation",
               "schema", "metrics", "scenarios", "runner", "sweep", "report", "wind_table", "offline")


def _outside_checkout(p: Path) -> bool:
    return not p.resolve().is_relative_to(REPO)


def _run(cmd, cwd, env, timeout=600) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, (f"{cmd} exited {r.returncode}\nstdout:\n{r.stdout[-4000:]}\n"
                               f"stderr:\n{r.stderr[-4000:]}")
    return r


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV", "PYTHONSAFEPATH")}
    env["COLUMNS"] = "250"  # rich tables: no folded scenario names
    return env


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of this checkout's sources."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "source"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    shutil.copytree(REPO / "src", src / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc", "*.nbi", "*.nbc"))
    dist = tmp / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", dist, src],
         cwd=tmp, env=_clean_env())
    wheels = list(dist.glob("aerowrench-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> dict:
    """A fresh venv outside the checkout with the wheel installed; returns paths and the env to use."""
    root = tmp_path_factory.mktemp("installed")
    assert _outside_checkout(root)
    env_dir = root / "venv"
    _run([sys.executable, "-m", "venv", env_dir], cwd=root, env=_clean_env())
    py = env_dir / "bin" / "python"
    purelib = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                        cwd=root, env=_clean_env()).stdout.strip())
    here = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (purelib / "_aerowrench_test_deps.pth").write_text("".join(f"{p}\n" for p in sorted(here)))
    env = _clean_env()
    env["VIRTUAL_ENV"] = str(env_dir)
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    # --ignore-installed: the current environment's aerowrench metadata is visible through the .pth
    _run([py, "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", wheel],
         cwd=root, env=env)
    work = root / "work"
    work.mkdir()
    return {"root": root, "env_dir": env_dir, "python": py, "exe": env_dir / "bin" / "aerowrench",
            "env": env, "cwd": work}


def test_wheel_ships_scenarios_and_models(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert len(SCENARIOS) > 10 and MODELS
    for s in SCENARIOS:
        assert f"aerowrench/experiments/scenarios/{s}" in names
    for m in MODELS:
        assert f"aerowrench/aero/models/{m}" in names
    assert any(m.endswith(".aero.npz") for m in MODELS)
    assert "aerowrench/py.typed" in names
    for sub in ("plant", "aero", "control", "estimation", "contact", "sim", "experiments", "io", "plots"):
        assert f"aerowrench/{sub}/__init__.py" in names
    stale = [f"aerowrench/{m}.py" for m in OLD_MODULES if f"aerowrench/{m}.py" in names]
    assert not stale, f"moved modules in the wheel: {stale}"


def test_imports_from_the_fresh_venv(venv):
    r = _run([venv["python"], "-c",
              "import aerowrench, sys; print(aerowrench.__file__); print(aerowrench.__version__)\n"
              "from aerowrench.experiments import scenario_dir, models_dir\n"
              "print(scenario_dir()); print(models_dir())"],
             cwd=venv["cwd"], env=venv["env"])
    file, version, scen, models = r.stdout.strip().splitlines()
    env_dir = venv["env_dir"].resolve()
    for p in (file, scen, models):
        assert Path(p).resolve().is_relative_to(env_dir), f"{p} is not inside the fresh venv {env_dir}"
        assert _outside_checkout(Path(p))
    assert version == VERSION


def test_version(venv):
    r = _run([venv["exe"], "--version"], cwd=venv["cwd"], env=venv["env"])
    assert r.stdout.strip() == f"aerowrench {VERSION}"


def test_list(venv):
    out = _run([venv["exe"], "list"], cwd=venv["cwd"], env=venv["env"]).stdout
    listed = [s.removesuffix(".toml") for s in SCENARIOS if s.removesuffix(".toml") in out]
    assert "exp2_contact_hover" in listed
    assert len(listed) > 10 and len(listed) == len(SCENARIOS)


def test_run(venv):
    out = venv["root"] / "run_exp6"
    _run([venv["exe"], "run", "exp6_impulse_hover", "--out", out], cwd=venv["cwd"], env=venv["env"])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["vehicle"] == "seed"
    assert (out / "log.parquet").is_file()


def test_reproduce(venv):
    out = venv["root"] / "reproduce"
    _run([venv["exe"], "reproduce", "--out", out], cwd=venv["cwd"], env=venv["env"], timeout=900)
    assert (out / "index.md").is_file()


def test_estimate_ulog(venv):
    if not SAMPLE_ULOG.is_file():
        pytest.skip(f"sample log not found at {SAMPLE_ULOG}")
    out = venv["root"] / "estimate"
    _run([venv["exe"], "estimate", SAMPLE_ULOG, "--out", out], cwd=venv["cwd"], env=venv["env"])
    assert (out / "metrics.json").is_file()
    assert (out / "estimate.parquet").is_file()
