"""Fixtures for the real-log I/O tests (tests/io)."""

from __future__ import annotations

from pathlib import Path

import pytest

SAMPLE = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "sample_px4_events.ulg"


@pytest.fixture(scope="session")
def sample_path() -> Path:
    if not SAMPLE.is_file():
        pytest.skip(f"sample log not found at {SAMPLE}")
    return SAMPLE


@pytest.fixture(scope="session")
def sample_bytes(sample_path) -> bytes:
    return sample_path.read_bytes()


@pytest.fixture(scope="session")
def sample(sample_path):
    """(log, px4_info) of the sample log, read once."""
    from aerowrench.io import read_ulog

    return read_ulog(sample_path)
