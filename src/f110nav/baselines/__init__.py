"""Baseline controllers behind the `Controller` interface, to benchmark f110nav side by side."""

from f110nav.baselines.ruckig_online import RuckigOnline
from f110nav.baselines.seed_checkpoint_1_1 import SeedCheckpoint11, SeedController
from f110nav.baselines.seed_checkpoint_1_2 import SeedCheckpoint12

__all__ = ["RuckigOnline", "SeedCheckpoint11", "SeedCheckpoint12", "SeedController"]
