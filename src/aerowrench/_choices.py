"""Names offered as choices (estimators, wind methods, log conventions), in a module that imports
nothing: the command line builds its parser from them without loading numpy, numba or pandas.

The modules that implement each choice import their tuple from here, so there is one list."""

from __future__ import annotations

#: External-wrench estimators (:mod:`aerowrench.estimation.wrench`).
ESTIMATORS = ("momentum", "acceleration", "hybrid")
#: Online wind estimation methods (:mod:`aerowrench.estimation.wind`).
WIND_METHODS = ("power", "force", "mlp", "fusion")
#: World/body frame conventions a CSV/Parquet log may declare (:mod:`aerowrench.io.tabular`).
FRAMES = ("ned-frd", "enu-flu")
#: Quaternion component orders a CSV/Parquet log may declare.
QUAT_ORDERS = ("wxyz", "xyzw")
#: What becomes of non-finite samples in a CSV/Parquet log's required columns.
NAN_POLICIES = ("coast", "drop", "raise")
