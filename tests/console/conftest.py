"""Console test fixtures: the loopback telemetry source (real zenoh sessions)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "apps" / "telemetry"))

from telemetry_source import TelemetrySource, free_port

from titan_driver.apps.telemetry import ServiceSettings


@pytest.fixture
def telemetry_settings(tmp_path: Path) -> ServiceSettings:
    return ServiceSettings(
        arm="arm0",
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        control_socket=str(tmp_path / "run" / "titan-arm0.sock"),
    )


@pytest.fixture
def source(telemetry_settings: ServiceSettings):
    with TelemetrySource(telemetry_settings, rate_hz=100.0) as src:
        yield src
