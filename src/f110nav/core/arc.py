"""Progress along a constant-curvature arc, measured from odometry poses.

The odometry frame's origin is arbitrary, so progress is measured relative to a reference pose
(the pose when the goal was set). For curvature k != 0 the arc is a circle of radius 1/k whose
centre sits 1/k to the left of the reference pose; progress is the swept angle times the radius,
phi / k with phi = atan2(k x, 1 - k y) in the reference frame. The angle is unwrapped from
message to message, so arcs longer than half a circle (20 m on a 1 m radius) count correctly.
Straight-line distance from the start, as the seed used, is wrong on arcs.
"""

from __future__ import annotations

import math

_STRAIGHT = 1e-9  # 1/m: below this curvature the arc is a straight line


class ArcTracker:
    """Signed arc length [m] travelled since a reference pose, one odometry pose at a time."""

    def __init__(self, x: float, y: float, theta: float, curvature: float) -> None:
        self._x0, self._y0 = x, y
        self._cos, self._sin = math.cos(theta), math.sin(theta)
        self._k = curvature
        self._phi = 0.0  # unwrapped swept angle [rad]

    @property
    def curvature(self) -> float:
        return self._k

    def progress(self, x: float, y: float) -> float:
        """Arc length [m] from the reference pose to the projection of (x, y) on the arc."""
        dx, dy = x - self._x0, y - self._y0
        lx = self._cos * dx + self._sin * dy
        ly = -self._sin * dx + self._cos * dy
        k = self._k
        if abs(k) < _STRAIGHT:
            return lx
        raw = math.atan2(k * lx, 1.0 - k * ly)
        step = math.remainder(raw - self._phi, math.tau)
        self._phi += step
        return self._phi / k
