"""Shared fixtures: a lockstep contact run recorded once per module that needs one."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "telemetry"))
sys.path.insert(0, str(Path(__file__).parent))
