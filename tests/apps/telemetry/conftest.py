"""Fixtures for the zenoh tests: real sessions on tcp/127.0.0.1:<free port>, scouting off."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from telemetry_source import TelemetrySource, free_port

from titan_driver.apps.telemetry import ServiceSettings


@pytest.fixture
def settings(tmp_path: Path) -> ServiceSettings:
    return ServiceSettings(
        arm="arm0",
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        control_socket=str(tmp_path / "run" / "titan-arm0.sock"),
    )


@pytest.fixture
def source(settings: ServiceSettings):
    with TelemetrySource(settings, rate_hz=200.0) as src:
        yield src
