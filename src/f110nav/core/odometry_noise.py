"""How noisy the odometry is: what the user configured, until the car standing still shows it.

The estimator weighs odometry against its model, and the learner weighs its hypotheses, by the
odometry's noise. A configured 2 mm on a simulator whose odometry is exact makes the filter
trust a model that is a little off over a measurement that is right; 0.5 mm configured on a
car with 5 mm of noise makes it chase the noise. While the car stands (nothing commanded), the
position changes from message to message by noise alone, and the speed is noise alone: both
are measured then, and replace the configured values from _SAMPLES messages on. The relative
speed noise (which only shows while moving) stays as configured. The error of the message
times (stamp jitter, what smoothing leaves of it) is the estimator's to measure: it sets
`time_std`.
"""

from __future__ import annotations

#: Messages at rest before the measured noise replaces the configured one.
_SAMPLES = 8
#: Consecutive positions further apart than this [m] are motion (a push, a reset), not noise.
_MOTION = 0.05
#: Floors of what is measured: position [m], speed [m/s].
MIN_POSITION_NOISE = 2e-5
MIN_SPEED_NOISE = 2e-4


class OdometryNoise:
    """position_noise [m], speed_noise (relative) and speed_noise_floor [m/s]: the priors."""

    def __init__(self, position_noise: float, speed_noise: float, speed_noise_floor: float) -> None:
        self._prior_position_var = position_noise**2
        self._prior_floor_var = speed_noise_floor**2
        self.speed_noise = speed_noise
        self.time_std = 0.0  # [s] error of one message's time, as the estimator last judged it
        self._last: float | None = None
        self._position_var = 0.0
        self._speed_var = 0.0
        self._count = 0

    @property
    def measured(self) -> bool:
        """Has the car stood still long enough to measure the noise?"""
        return self._count >= _SAMPLES

    @property
    def position_var(self) -> float:
        """Variance [m^2] of one odometry position."""
        if not self.measured:
            return self._prior_position_var
        return max(self._position_var, MIN_POSITION_NOISE**2)

    @property
    def floor_var(self) -> float:
        """Variance [m^2/s^2] of the odometry speed at rest."""
        if not self.measured:
            return self._prior_floor_var
        return max(self._speed_var, MIN_SPEED_NOISE**2)

    def speed_var(self, speed: float) -> float:
        """Variance [m^2/s^2] of one odometry speed reading of `speed` [m/s]."""
        return (self.speed_noise * speed) ** 2 + self.floor_var

    def at_rest(self, position: float, speed: float) -> None:
        """One odometry message (position [m], speed [m/s]) taken while the car stands."""
        if self._last is not None and abs(position - self._last) <= _MOTION:
            self._count += 1
            weight = 1.0 / min(self._count, 64)
            self._position_var += (0.5 * (position - self._last) ** 2 - self._position_var) * weight
            self._speed_var += (speed * speed - self._speed_var) * weight
        self._last = position

    def moving(self) -> None:
        """The car moves (or is commanded): consecutive messages no longer show noise alone."""
        self._last = None
