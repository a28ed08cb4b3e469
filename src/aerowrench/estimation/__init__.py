"""Estimation: what the vehicle's measurements say about the external wrench and the wind.

:mod:`~aerowrench.estimation.wrench` holds the momentum-based, acceleration-based and hybrid
external-wrench estimators behind one interface (:class:`WrenchEstimator`,
:func:`make_estimator`), which see measurements only (SPEC §4);
:mod:`~aerowrench.estimation.wind` the online wind estimators (power, force, MLP, fusion EKF,
:class:`WindEstimator`) that use the wind-tunnel aerodynamic model to split the external wrench
into its aerodynamic and contact parts.
"""

from __future__ import annotations

from .._lazy import lazy_names

#: public name -> submodule, loaded on first use (the wind filter pulls in numba and scipy)
_NAMES = {
    **dict.fromkeys(("EstimatorGains", "EstimatorState", "initial_state", "estimator_update",
                     "WrenchEstimator", "ESTIMATORS", "make_estimator"), "wrench"),
    **dict.fromkeys(("WIND_METHODS", "WindEstimatorParams", "WindEstimator", "WindState", "WindOutput",
                     "model_eval"), "wind"),
}

__all__ = list(_NAMES)


__getattr__, __dir__ = lazy_names(__name__, _NAMES)
