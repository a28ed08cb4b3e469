"""Exceptions that name the offending field."""

from __future__ import annotations


class AerowrenchError(Exception):
    """Base class of every error aerowrench raises on bad input."""


class ParameterError(AerowrenchError, ValueError):
    """An invalid parameter value.

    Parameters
    ----------
    field : str
        Dotted name of the offending field (``"VehicleParams.mass"``).
    reason : str
        Why the value is rejected, with the value itself.
    """

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


class ScenarioError(AerowrenchError, ValueError):
    """A scenario file that cannot be loaded (syntax, unknown field, bad value)."""


class LogError(AerowrenchError, ValueError):
    """A flight log that cannot be read (corrupt, truncated, missing topics or columns)."""
