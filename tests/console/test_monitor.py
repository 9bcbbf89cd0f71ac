import subprocess
import sys

from console_fixtures import demo_payloads

from titan_driver.apps.cli.subcommands.monitor import plain_line


def test_plain_line_summarises_payloads():
    line = plain_line(demo_payloads())
    assert "mode=position_impedance" in line and "misses=3" in line
    assert "pos=1.200,0.100,0.350m" in line and "F=1.5,-0.8,-40.0N" in line
    assert plain_line(demo_payloads(), imperial=True).count("lbf") == 1
    assert plain_line({}) == "waiting for telemetry"


def test_titan_monitor_plain_streams_from_the_public_endpoint(source, telemetry_settings):
    out = subprocess.run(
        [sys.executable, "-m", "titan_driver.apps.cli.main", "monitor", "--plain", "--connect",
         telemetry_settings.listen[0], "--duration", "1.5", "--interval", "0.25"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "driver alive" in lines
    assert any("F=1.5,-0.8," in line and "mode=position_impedance" in line for line in lines), lines
