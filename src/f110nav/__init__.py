"""f110nav: time-optimal 1-D driving for F1/10 cars, from odometry, with latency compensation.

The core (this namespace) needs only numpy; ROS 2, plotting and Ruckig are optional extras.
"""

from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import Controller, DriveCommand, Navigation, NavStatus, Phase
from f110nav.core.profile import optimal_time
from f110nav.core.speed_loop import FirstOrder, Ideal, RateLimited, SpeedLoop
from f110nav.errors import ConfigError

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "Controller",
    "DriveCommand",
    "FirstOrder",
    "Ideal",
    "Latency",
    "MotionLimits",
    "NavStatus",
    "Navigation",
    "Phase",
    "RateLimited",
    "SpeedLoop",
    "optimal_time",
]
