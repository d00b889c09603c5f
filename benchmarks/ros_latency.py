"""Odometry-in to command-out latency of the navigation node, over DDS on loopback.

This process is the car: a `CarSimulator` (ut-automata) whose true pose goes out as
`nav_msgs/Odometry` at 40 Hz and at 1 kHz, and which drives on the commands that come back. It
sends a new goal every 2 s (+1 m, -1 m, ...), so the node under test runs its estimator and the
time-optimal law while accelerating, braking, stopping and idling. Two nodes are measured side by
side, each in its own process with `trigger:=odometry` (one command per odometry message, its
header carrying the odometry's stamp):

- `echo`: the least a Python node can do — odometry bytes in, a command with the same stamp out
  (rclpy + DDS, the floor);
- `f110nav ros nav` with the EventsExecutor, and with the SingleThreadedExecutor (its default
  for the timer trigger).

Latency is read from DDS timestamps on one clock, so this probe's own Python receive path is not
counted: "sent" = the node's writer stamped the command, "received" = it reached this process's
DDS reader, both measured from the odometry's publication. Loss counts odometry messages never
answered, after both directions matched and a warm-up. With two or more CPUs the probe runs on
CPU 0 and the node on CPU 1 (as a car would pin its control node; `--no-pin` to compare).

Every process here runs in f110nav's local mode (DDS on loopback, `configure_environment`);
`--profile fastdds-default` gives them a profile file of their own with nothing in it instead
(Fast DDS and rmw_fastrtps defaults), to compare. It waits until the 1-minute load average is
below `--max-load` (other work on a 2-CPU machine distorts the figures) and prints the load it
measured under.

    python benchmarks/ros_latency.py [--quick] [--runs N] [--no-pin] [--profile loopback|fastdds-default]
        [--nodes echo,events,single] [--rates 40,1000]

`--nodes` says which nodes are measured and in what order (a name may come twice: `events,echo,events`
measures the echo floor between two runs of the node, so a load that changes over the run shows
as a change between them); `--rates` which odometry rates (a 1 kHz phase leaves a watching
page behind for seconds, which loads the CPU the next 40 Hz phase runs on).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from f110nav.ros import configure_environment

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never leave loopback
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))

FULL = ((40.0, 1200), (1000.0, 6000))  # odometry rate [Hz], messages measured (whole goal periods)
QUICK = ((40.0, 240), (1000.0, 2000))
GOAL_PERIOD = 2.0  # s between goals
CPUS = sorted(os.sched_getaffinity(0))
PIN = len(CPUS) >= 2  # (--no-pin: False)
EMPTY_PROFILE = '<?xml version="1.0"?>\n<dds xmlns="http://www.eprosima.com"><profiles/></dds>\n'


def echo_node() -> None:
    """The floor: raw odometry in, a zero command with the same stamp out."""
    import amrl_msgs.msg
    import f110nav_msgs.msg
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.experimental.events_executor import EventsExecutor

    from f110nav.ros import odometry_qos
    from f110nav.ros.cdr import encode_amrl_drive
    from f110nav.ros.convert import Stamp

    rclpy.init()
    node = rclpy.create_node("latency_echo")
    pub = node.create_publisher(amrl_msgs.msg.AckermannCurvatureDriveMsg, "/ackermann_curvature_drive", 10)

    def on_odom(data: bytes) -> None:
        sec, nanosec = int.from_bytes(data[4:8], "little", signed=True), int.from_bytes(data[8:12], "little")
        pub.publish(encode_amrl_drive(Stamp(sec, nanosec), "base_link", 0.0, 0.0))

    node.create_subscription(Odometry, "/odom", on_odom, odometry_qos(), raw=True)  # as the nav node
    node.create_subscription(f110nav_msgs.msg.DriveGoal, "/nav/goal", lambda _: None, 10)  # same graph as nav
    executor = EventsExecutor()
    executor.add_node(node)
    stop = {"requested": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(requested=True))
    while not stop["requested"]:
        executor.spin_once(timeout_sec=0.05)


@dataclass
class Run:
    """What one measurement collected: keys are odometry stamps [ns]."""

    sent: dict[int, int] = field(default_factory=dict)  # -> odometry publication time [ns]
    answered: dict[int, tuple[int, int]] = field(default_factory=dict)  # -> (command sent, received) [ns]
    stop_errors: list[float] = field(default_factory=list)  # |travel - goal| when each goal period ends [m]


class Car:
    """The probe: a simulated car on DDS, and the bookkeeping of what the node answered."""

    def __init__(self) -> None:
        import amrl_msgs.msg
        import f110nav_msgs.msg
        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data

        rclpy.init()
        self.node = rclpy.create_node("latency_car")
        self.odom_pub = self.node.create_publisher(Odometry, "/odom", qos_profile_sensor_data)
        self.goal_pub = self.node.create_publisher(f110nav_msgs.msg.DriveGoal, "/nav/goal", 10)
        self.goal_type = f110nav_msgs.msg.DriveGoal
        self.node.create_subscription(
            amrl_msgs.msg.AckermannCurvatureDriveMsg, "/ackermann_curvature_drive", self._on_drive, 1000, raw=True
        )
        self.executor = SingleThreadedExecutor()  # the EventsExecutor does not pass MessageInfo here
        self.executor.add_node(self.node)
        self.run = Run()
        self.reset()

    def reset(self) -> None:
        """A new car at rest, goals from now on (one per node under test)."""
        from f110nav.sim.car import CarSimulator
        from f110nav.sim.presets import load_car

        self.sim = CarSimulator(load_car("ut-automata"), seed=1)
        self.sim_base, self.begin, self.driving = 0.0, time.perf_counter(), False  # the car's clock runs while driving
        self.goal_sign, self.goal_total, self.next_goal = 1.0, 0.0, 0.0

    def _on_drive(self, data: bytes, info: Any) -> None:
        from f110nav.core.navigation import DriveCommand
        from f110nav.ros.cdr import decode_amrl_drive

        (sec, nanosec), velocity, curvature = decode_amrl_drive(data)
        stamp = sec * 1_000_000_000 + nanosec
        if stamp in self.run.sent and stamp not in self.run.answered:
            self.run.answered[stamp] = (info["source_timestamp"], info["received_timestamp"])
        if self.driving:
            self.sim.send(DriveCommand(velocity, curvature), self.sim_now())

    def sim_now(self) -> float:
        """The car's clock [s]: it stands still between measurements."""
        return self.sim_base + (time.perf_counter() - self.begin)

    def matched(self) -> tuple[int, int, int]:
        """Readers of the odometry and of the goals matched so far, and drive publishers seen."""
        return (
            self.odom_pub.get_subscription_count(),
            self.goal_pub.get_subscription_count(),
            self.node.count_publishers("/ackermann_curvature_drive"),
        )

    def wait_matched(self, before: tuple[int, int, int], timeout: float = 30.0) -> None:
        """Until the node under test is matched: one more of each than `before` it started (a
        live view listening counts too; waiting for "at least one" then sent the first goal
        before the node heard it, and every stop error of the run read 1000 mm)."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            if all(now > then for now, then in zip(self.matched(), before, strict=True)):
                return
            self.executor.spin_once(timeout_sec=0.05)
        raise SystemExit("the node under test did not match within 30 s")

    def wait_unmatched(self, before: tuple[int, int, int], timeout: float = 10.0) -> None:
        """Until a stopped node's endpoints are gone again (so the next node's `before` is right)."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline and any(
            now > then for now, then in zip(self.matched(), before, strict=True)
        ):
            self.executor.spin_once(timeout_sec=0.05)

    def drive(self, rate: float, count: int) -> Run:
        """Publish `count` odometry messages of the simulated car at `rate` [Hz], goals every 2 s."""
        from f110nav.ros.cdr import encode_odometry
        from f110nav.ros.convert import Stamp
        from f110nav.sim.car import OdometryMsg

        self.run = Run()
        self.driving, self.begin, period = True, time.perf_counter(), 1.0 / rate
        for i in range(count):
            target = self.begin + i * period
            while (now := time.perf_counter()) < target:
                self.executor.spin_once(timeout_sec=min(target - now, 0.0005))
            t = self.sim_now()
            if t >= self.next_goal:
                if self.next_goal > 0.0:
                    self.run.stop_errors.append(abs(self.sim.travel - self.goal_total))
                self.goal_total += self.goal_sign
                self.goal_pub.publish(self.goal_type(distance=self.goal_sign, curvature=0.0))
                self.goal_sign, self.next_goal = -self.goal_sign, self.next_goal + GOAL_PERIOD
            self.sim.advance_to(t)
            x, y, theta = self.sim.pose
            speed = self.sim.speed
            stamp_ns = time.time_ns()
            odometry = OdometryMsg((x, y), theta, (speed, 0.0), 0.0, 0.0)
            data = encode_odometry(Stamp(*divmod(stamp_ns, 1_000_000_000)), "odom", "base_footprint", odometry)
            self.run.sent[stamp_ns] = stamp_ns
            self.odom_pub.publish(data)
        self.sim_base, self.driving = self.sim_base + count * period, False
        settle = time.perf_counter() + 0.5
        while time.perf_counter() < settle:  # late answers still count
            self.executor.spin_once(timeout_sec=0.01)
        return self.run

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def start(command: list[str]) -> subprocess.Popen[bytes]:
    pin = (lambda: os.sched_setaffinity(0, {CPUS[1]})) if PIN else None
    return subprocess.Popen(command, env=os.environ.copy(), preexec_fn=pin)


NAV = [
    *(sys.executable, "-m", "f110nav.cli", "ros", "nav", "--ros-args"),
    *("-p", "trigger:=odometry", "-p", "sensor_latency:=0.0"),
]
NODES = {
    "echo": [sys.executable, __file__, "--echo-node"],
    "f110nav ros nav": [*NAV, "-p", "executor:=events"],
    "f110nav ros nav, SingleThreadedExecutor": [*NAV, "-p", "executor:=single"],
}
#: `--nodes` names -> NODES keys.
SHORT = {"echo": "echo", "events": "f110nav ros nav", "single": "f110nav ros nav, SingleThreadedExecutor"}


def measure(car: Car, name: str, rates: tuple[tuple[float, int], ...]) -> list[tuple[Any, ...]]:
    before = car.matched()
    process = start(NODES[name])
    rows = []
    try:
        car.wait_matched(before)
        car.reset()
        car.drive(40.0, 80)  # warm-up: both directions matched, node imported and running
        for rate, count in rates:
            run = car.drive(rate, count)
            pairs = [(run.answered[k][0] - s, run.answered[k][1] - s) for k, s in run.sent.items() if k in run.answered]
            ms = np.array(pairs, dtype=float).reshape(-1, 2) / 1e6
            sent, received = ms[:, 0], ms[:, 1]
            stop = max(run.stop_errors) * 1000 if run.stop_errors and name != "echo" else float("nan")
            rows.append(
                (name, rate, count, *np.percentile(sent, [50, 99]), *np.percentile(received, [50, 99]), received.max(),
                 count - len(pairs), stop)
            )  # fmt: skip
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=10)
        car.wait_unmatched(before)
    return rows


def load() -> float:
    """The 1-minute load average."""
    return os.getloadavg()[0]


def wait_for_quiet(max_load: float, patience: float) -> float:
    """Wait (up to `patience` s) until the 1-minute load average is below `max_load`; the load then."""
    deadline = time.monotonic() + patience
    while (now := load()) >= max_load and time.monotonic() < deadline:
        print(f"load average {now:.2f} >= {max_load:g}: waiting for other work to finish", flush=True)
        time.sleep(15.0)
    return load()


def table(rows: list[tuple[Any, ...]]) -> None:
    floors: dict[float, list[float]] = {}
    for name, rate, _, _, _, p50, *_ in rows:
        if name == "echo":
            floors.setdefault(rate, []).append(p50)
    floor = {rate: float(np.mean(p50s)) for rate, p50s in floors.items()}  # the mean of the echo runs
    print("| node | odometry rate | messages | sent p50 [ms] | sent p99 [ms] | received p50 [ms] | received p99 [ms] "
          "| received max [ms] | received p50 / echo | lost | max stop error [mm] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, rate, count, s50, s99, r50, r99, rmax, lost, stop in rows:
        ratio = r50 / floor[rate] if rate in floor else math.nan
        print(f"| {name} | {rate:g} Hz | {count} | {s50:.3f} | {s99:.3f} | {r50:.3f} | {r99:.3f} | {rmax:.3f} "
              f"| {ratio:.2f} | {lost} | {'-' if stop != stop else f'{stop:.2f}'} |")  # fmt: skip


def ranges(runs: list[list[tuple[Any, ...]]]) -> None:
    """Each figure as the range over the runs (no best run)."""
    print(f"\nRange over {len(runs)} runs:\n")
    print("| node | odometry rate | received p50 [ms] | received p99 [ms] | received max [ms] | lost |")
    print("|---|---|---|---|---|---|")
    for i, (name, rate, *_rest) in enumerate(runs[0]):
        column = np.array([[run[i][5], run[i][6], run[i][7], run[i][8]] for run in runs], dtype=float)
        low, high = column.min(axis=0), column.max(axis=0)
        cells = [f"{lo:.2f}-{hi:.2f}" for lo, hi in zip(low[:3], high[:3], strict=True)]
        print(f"| {name} | {rate:g} Hz | {' | '.join(cells)} | {low[3]:.0f}-{high[3]:.0f} |")


def parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="benchmarks/ros_latency.py",
        description="Odometry-in to command-out latency of `f110nav ros nav` over DDS on loopback, against a "
        "do-nothing rclpy echo node: percentiles from DDS timestamps, messages lost, stop errors.",
    )
    parser.add_argument(
        "--quick", action="store_true",
        help="a short check (under 30 s): 240 messages at 40 Hz and 2000 at 1 kHz, the echo node and the "
        "EventsExecutor node only; the full run measures 1200 and 6000, and the SingleThreadedExecutor too",
    )  # fmt: skip
    parser.add_argument("--runs", type=int, default=1, help="repeat N times and print each figure's range")
    parser.add_argument("--no-pin", action="store_true", help="do not pin the probe and the node to CPUs 0 and 1")
    parser.add_argument(
        "--profile", choices=("loopback", "fastdds-default"), default="loopback",
        help="loopback: f110nav's local mode (the default); fastdds-default: a profile file with nothing in it",
    )  # fmt: skip
    parser.add_argument(
        "--max-load", type=float, default=1.5, help="wait until the 1-minute load average is below this (default 1.5)"
    )
    parser.add_argument("--patience", type=float, default=600.0, help="wait at most this long for it [s]")
    parser.add_argument(
        "--nav-param", action="append", default=[], metavar="NAME:=VALUE",
        help="one more ROS parameter for the nodes under test (repeatable), e.g. adapt:=false",
    )  # fmt: skip
    parser.add_argument(
        "--nodes", default=None, metavar="LIST",
        help="nodes to measure, in order, comma-separated, repeats allowed: echo, events (the nav node on the "
        "EventsExecutor), single (on the SingleThreadedExecutor); default echo,events,single (--quick: echo,events)",
    )  # fmt: skip
    parser.add_argument(
        "--rates", default="40,1000", metavar="LIST",
        help="odometry rates [Hz] to measure at, comma-separated: 40, 1000 or both (default 40,1000)",
    )  # fmt: skip
    parser.add_argument("--echo-node", action="store_true", help=argparse.SUPPRESS)  # internal: the echo process
    options = parser.parse_args()
    if options.runs < 1:
        parser.error(f"--runs must be an integer >= 1, got {options.runs}")
    options.node_list = _listed(parser, "--nodes", options.nodes, SHORT) if options.nodes else None
    options.rate_list = [float(r) for r in _listed(parser, "--rates", options.rates, {"40": "40", "1000": "1000"})]
    return options


def _listed(parser: argparse.ArgumentParser, option: str, text: str, allowed: dict[str, str]) -> list[str]:
    """A comma-separated option's values, each one of `allowed` (else a one-line usage error)."""
    values = [part.strip() for part in text.split(",")]
    for value in values:
        if value not in allowed:
            parser.error(f"{option}: {value!r} is not one of {', '.join(allowed)}")
    return [allowed[value] for value in values]


def main() -> None:
    global PIN
    options = parse()
    if options.echo_node:
        echo_node()
        return
    PIN = PIN and not options.no_pin
    for name in NODES:
        if name != "echo":
            NODES[name] += [arg for param in options.nav_param for arg in ("-p", param)]
    rates = tuple(pair for pair in (QUICK if options.quick else FULL) if pair[0] in options.rate_list)
    names = options.node_list or (["echo", "f110nav ros nav"] if options.quick else list(NODES))
    with tempfile.TemporaryDirectory(prefix="f110nav-latency-") as folder:
        if options.profile == "fastdds-default":
            empty = Path(folder) / "empty.xml"
            empty.write_text(EMPTY_PROFILE, encoding="utf-8")
            os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(empty)
        configure_environment()  # the probe and every node it starts: local mode
        before = wait_for_quiet(options.max_load, options.patience)
        if PIN:
            os.sched_setaffinity(0, {CPUS[0]})
        began = time.perf_counter()
        car = Car()
        runs = []
        try:
            for _ in range(options.runs):
                runs.append([row for name in names for row in measure(car, name, rates)])
        finally:
            car.close()
        after = load()
    mode = "quick" if options.quick else "full"
    extra = f"; nodes with {' '.join(options.nav_param)}" if options.nav_param else ""
    if options.nodes or options.rates != "40,1000":
        extra += f"; nodes {options.nodes or 'default'}, rates {options.rates} Hz"
    print(f"CPU pinning: {'probe on one CPU, node on another' if PIN else 'none'}; profile: {options.profile}{extra}; "
          f"{mode}; 1-minute load average {before:.2f} before, {after:.2f} after; "
          f"{time.perf_counter() - began:.0f} s")  # fmt: skip
    for i, rows in enumerate(runs, 1):
        if len(runs) > 1:
            print(f"\nRun {i}:\n")
        table(rows)
    if len(runs) > 1:
        ranges(runs)


if __name__ == "__main__":
    main()
