"""The observer node every ROS 2 graph test uses."""

from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture
def observer() -> Iterator[object]:
    from tests.ros.graph import Observer

    obs = Observer()
    yield obs
    obs.close()
