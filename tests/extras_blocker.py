"""Run the CLI as in a plain `pip install -e .`: the optional extras' imports fail.

`python -c BLOCKER MODULES ARGS...`: a meta-path finder refuses every module whose top-level
name is in the comma-separated MODULES before anything else may find it, then runs `f110nav
ARGS...`. Used by tests/test_bad_inputs.py and benchmarks/bad_inputs.py.
"""

from __future__ import annotations

BLOCKER = """
import importlib.abc, sys
BLOCKED = set(sys.argv[1].split(","))
class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
        return None
sys.meta_path.insert(0, Blocker())
sys.argv = ["f110nav", *sys.argv[2:]]
from f110nav.cli import main
main()
"""
#: What the extras bring (pyproject.toml: plot, logs, ruckig, dask, ros) and the interface
#: packages `f110nav ros build-interfaces` adds, blocked all at once.
NO_EXTRAS = (
    "matplotlib,rosbags,mcap,mcap_ros2,ruckig,dask,distributed,rclpy,rpyutils,nav_msgs,geometry_msgs,std_msgs,"
    "rosgraph_msgs,amrl_msgs,ackermann_msgs,tf2_msgs,f110nav_msgs"
)
