"""Where a process runs on a small machine shared with the car's nodes (Linux CPU affinity).

Two CPUs, a nav node, a simulator and a live view: pinning the node to one CPU and the view to
the other keeps the view's own work off the node's CPU (benchmarks/view_latency.py measures what
the node's latency still loses to it).
"""

from __future__ import annotations

import os
from pathlib import Path


def cpus_allowed() -> list[int] | None:
    """The CPUs this process may run on, in order; None where the platform has no affinity."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    return sorted(os.sched_getaffinity(0))


def cpu_problem(option: str, cpu: int) -> str | None:
    """Why `cpu` cannot be used for `option` (None: it can), naming the CPUs that can."""
    allowed = cpus_allowed()
    if allowed is None:
        return f"{option} needs Linux (CPU affinity); leave it out here"
    if cpu not in allowed:
        return f"{option} must be one of the CPUs this process may use ({', '.join(map(str, allowed))}), got {cpu}"
    return None


def pin_process(cpu: int) -> None:
    """Every thread of this process (numpy's included) and all it starts later onto `cpu`."""
    tasks = Path("/proc/self/task")
    for task in tasks.iterdir() if tasks.is_dir() else [Path("0")]:
        os.sched_setaffinity(int(task.name), {cpu})
