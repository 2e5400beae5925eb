"""Configuration of ``uwfuse estimate`` (the [estimate] table)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EstimateConfig:
    """Front-end parameters (filled in by the estimate issue)."""

    max_corners: int = 500
