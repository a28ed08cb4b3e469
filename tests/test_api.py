"""The public API: every name of ``aerowrench.__all__`` resolves, and importing the package is cheap."""

import subprocess
import sys

import aerowrench


def test_every_public_name_resolves():
    for name in aerowrench.__all__:
        assert getattr(aerowrench, name) is not None, name
    assert aerowrench.Observer.__module__ == "aerowrench.observer"
    assert aerowrench.simulate.__module__ == "aerowrench.sim.harness"


def test_import_is_light():
    """``import aerowrench`` loads neither numpy nor numba: the CLI's start-up pays only for its command."""
    code = "import sys, aerowrench; print(int('numpy' in sys.modules), int('numba' in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["0", "0"]


def test_docs_api_lists_every_public_name():
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "docs" / "api.md"
    text = doc.read_text(encoding="utf-8")
    missing = [n for n in aerowrench.__all__ if f"`{n}`" not in text]
    assert not missing, missing


def test_every_subpackage_name_resolves():
    import importlib

    for pkg in ("plant", "aero", "control", "estimation", "contact", "sim", "experiments", "io", "plots"):
        m = importlib.import_module(f"aerowrench.{pkg}")
        for name in m.__all__:
            assert getattr(m, name) is not None, f"aerowrench.{pkg}.{name}"


def test_lazy_mujoco_names_match_the_module():
    import pytest

    pytest.importorskip("mujoco")
    import aerowrench.plant as plant
    import aerowrench.plant.mujoco as mj

    assert set(plant._MUJOCO_NAMES) == set(mj.__all__)
