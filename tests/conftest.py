"""Fixtures shared by every test module (helpers themselves are in :mod:`tests.helpers`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.helpers.data import shared_data_path


@pytest.fixture(scope="session")
def shared_data() -> Callable[..., Path]:
    """``shared_data("mcap", "nav2_turtlebot.mcap")``: that path under ``../shared/data``, or
    the test skips, naming the absent file."""
    return shared_data_path
