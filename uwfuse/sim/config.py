"""Configuration of ``uwfuse simulate`` (the [sim] table)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SimConfig:
    """Simulator parameters (filled in by the simulate issue)."""

    camera_fps: float = 30.0
