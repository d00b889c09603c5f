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


def arc_step(curvature: float, length: float) -> tuple[float, float, float]:
    """Displacement (dx, dy [m], dtheta [rad]) in the start frame after `length` [m] of arc.

    Written as chord times direction, chord = length * sin(h) / h with h = half the turn, so it
    stays exact for curvatures down to zero (sin(k s) / k loses digits as k -> 0).
    """
    half = 0.5 * curvature * length
    # sin(h)/h = 1 - h^2/6 + ...: below 1e-8 the correction is under 1e-16 (and a subnormal h
    # would lose digits in the division).
    chord = length if abs(half) < 1e-8 else length * math.sin(half) / half
    return chord * math.cos(half), chord * math.sin(half), 2.0 * half


class ArcTracker:
    """Signed arc length [m] travelled since a reference pose, one odometry pose at a time."""

    def __init__(self, x: float, y: float, theta: float, curvature: float) -> None:
        self._x0, self._y0 = x, y
        self._cos, self._sin = math.cos(theta), math.sin(theta)
        self._k = curvature
        self._phi = 0.0  # unwrapped swept angle [rad] of the last committed pose
        self._peeked = 0.0

    @classmethod
    def through(cls, x: float, y: float, theta: float, curvature: float, progress: float) -> ArcTracker:
        """The arc on which the pose (x, y, theta) lies `progress` [m] after the reference.

        Re-anchoring after an odometry jump: the new frame continues the old progress.
        """
        theta0 = theta - curvature * progress
        dx, dy, _ = arc_step(curvature, progress)
        c, s = math.cos(theta0), math.sin(theta0)
        tracker = cls(x - (c * dx - s * dy), y - (s * dx + c * dy), theta0, curvature)
        tracker._phi = tracker._peeked = curvature * progress
        return tracker

    @property
    def curvature(self) -> float:
        return self._k

    def progress(self, x: float, y: float, *, commit: bool = True) -> float:
        """Arc length [m] from the reference pose to the projection of (x, y) on the arc.

        With commit=False the pose is only evaluated (an outlier must not move the unwrapping);
        `commit()` then accepts the last evaluated pose.
        """
        dx, dy = x - self._x0, y - self._y0
        lx = self._cos * dx + self._sin * dy
        ly = -self._sin * dx + self._cos * dy
        k = self._k
        if abs(k) < _STRAIGHT:
            return lx
        raw = math.atan2(k * lx, 1.0 - k * ly)
        self._peeked = self._phi + math.remainder(raw - self._phi, math.tau)
        if commit:
            self._phi = self._peeked
        return self._peeked / k

    def commit(self) -> None:
        self._phi = self._peeked
