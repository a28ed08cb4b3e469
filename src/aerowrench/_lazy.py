"""Lazily loaded public names: a package lists them, their submodules load on first use."""

from __future__ import annotations

import importlib
import sys


def lazy_names(package: str, names: dict[str, str]):
    """``(__getattr__, __dir__)`` for ``package``, whose ``names`` (name -> submodule, relative to the
    package) are imported on first access and then kept in the package's namespace."""

    def __getattr__(name: str):
        mod = names.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{mod}", package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__():
        m = sys.modules[package]
        return sorted(set(vars(m)) | set(getattr(m, "__all__", ())))

    return __getattr__, __dir__
