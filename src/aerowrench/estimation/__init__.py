"""Estimation: what the vehicle's measurements say about the external wrench and the wind.

:mod:`~aerowrench.estimation.wrench` holds the momentum-based, acceleration-based and hybrid
external-wrench estimators behind one interface (:class:`WrenchEstimator`,
:func:`make_estimator`), which see measurements only (SPEC §4);
:mod:`~aerowrench.estimation.wind` the online wind estimators (power, force, MLP, fusion EKF,
:class:`WindEstimator`) that use the wind-tunnel aerodynamic model to split the external wrench
into its aerodynamic and contact parts.
"""

from __future__ import annotations

from .wind import WIND_METHODS, WindEstimator, WindEstimatorParams, model_eval
from .wrench import (
    ESTIMATORS,
    EstimatorGains,
    EstimatorState,
    WrenchEstimator,
    estimator_update,
    initial_state,
    make_estimator,
)

__all__ = [
    # wrench
    "EstimatorGains",
    "EstimatorState",
    "initial_state",
    "estimator_update",
    "WrenchEstimator",
    "ESTIMATORS",
    "make_estimator",
    # wind
    "WIND_METHODS",
    "WindEstimatorParams",
    "WindEstimator",
    "model_eval",
]
