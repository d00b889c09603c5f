"""pip-only ROS 2 tools: send a goal, watch the status, get or set a parameter.

`f110nav ros goal|status|param` are thin wrappers over `send_goal`, `watch_status` and
`parameter`, so a user with nothing but pip can drive the car (a ROS 2 distro's `ros2 topic pub`
and `ros2 param set` do the same). Each tool is one short-lived DDS participant in local mode
(`configure_environment`), with no parameter services of its own; SIGINT and SIGTERM end it
without a traceback.

Errors are one line: `ToolError` (what the graph did or did not do: exit code 1) or `ConfigError`
(a bad argument, named by its field: exit code 2 at the command line).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from f110nav.core.limits import MotionLimits
from f110nav.core.navigation import validate_goal
from f110nav.errors import ConfigError, require_range
from f110nav.ros import configure_environment, startup_error

#: Statuses whose reason carries a changing number ("odometry is 0.312 s old"): for change
#: detection every number in a reason counts as the same.
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
#: A goal this short may need no motion and show as done at once: a done status this long after
#: delivery, with no driving seen, is then that goal's.
_NO_MOTION = 0.01  # m
_NO_MOTION_SETTLE = 1.0  # s
#: How long a delivered goal may take to show in the status before the node is said to refuse it.
_TAKE_TIMEOUT = 3.0  # s


class ToolError(Exception):
    """What the ROS graph did not do, in one line; `code` is the exit code."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


class StopSignalError(Exception):
    """SIGINT or SIGTERM arrived while a tool waited."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def domain() -> str:
    return os.environ.get("ROS_DOMAIN_ID", "0")


class Session:
    """One rclpy context and node for a tool. SIGINT / SIGTERM only set a flag; the waits raise
    `StopSignalError` so the tool can end the way it chooses."""

    def __init__(self, name: str) -> None:
        configure_environment()
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.signalled: int | None = None
        self._previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        self.context = Context()
        self.node: Any = None
        try:
            rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node(
                f"f110nav_{name}_{os.getpid()}", context=self.context, start_parameter_services=False,
                enable_rosout=False,
            )  # fmt: skip
        except Exception as error:  # RCLError (not importable by name everywhere): DDS refused to start
            self.close()
            raise ToolError(startup_error(error)) from None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.signalled = signum

    def check(self) -> None:
        if self.signalled is not None:
            raise StopSignalError(self.signalled)

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until `condition()` holds (True) or `timeout` [s] passes (False)."""
        deadline = time.monotonic() + timeout
        while True:
            self.check()
            if condition():
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(0.05, remaining))

    def call(self, service_type: Any, name: str, request: Any, timeout: float, missing: str = "") -> Any:
        """One service call; ToolError (`missing`, if given) if the service is not there or does not
        answer in time."""
        client = self.node.create_client(service_type, name)
        try:
            if not self.spin_until(client.service_is_ready, timeout):
                raise ToolError(missing or f"no service {name} within {timeout:g} s (ROS_DOMAIN_ID={domain()})")
            future = client.call_async(request)
            if not self.spin_until(future.done, timeout):
                raise ToolError(f"{name} did not answer within {timeout:g} s")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        import rclpy

        if getattr(self, "executor", None) is not None:
            self.executor.shutdown()
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        rclpy.try_shutdown(context=self.context)
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


@contextmanager
def session(name: str) -> Iterator[Session]:
    s = Session(name)
    try:
        yield s
    finally:
        s.close()


def _interfaces() -> Any:
    try:
        import f110nav_msgs.msg
    except ImportError:
        raise ToolError(
            "f110nav_msgs is not importable: pip install 'f110nav[ros]' and run `f110nav ros build-interfaces`", 2
        ) from None
    return f110nav_msgs.msg


def _reliable(depth: int) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


# ---------------------------------------------------------------------------------------------
# status


def status_fields(msg: Any) -> dict[str, Any]:
    """Every field of a NavStatus message as JSON-ready values (the header as stamp and frame_id;
    NaN as None)."""
    out: dict[str, Any] = {}
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if name == "header":
            out["stamp"] = value.stamp.sec + 1e-9 * value.stamp.nanosec
            out["frame_id"] = value.frame_id
        elif isinstance(value, float) and not math.isfinite(value):
            out[name] = None
        else:
            out[name] = value
    return out


def format_status(msg: Any) -> str:
    """One line for a person: stamp, phase, goal, where the car is, and the reason."""
    stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    done = "done" if msg.done else "driving" if msg.phase not in ("idle", "no_odometry", "stale") else "-"
    line = (
        f"{stamp:.3f}  {msg.phase:<11} {done:<7}  goal {msg.goal:+.3f} m  k {msg.curvature:+.3f} 1/m"
        f"  at {msg.measured_position:+.4f} m (odometry {msg.odometry_position:+.4f} m)"
        f"  to go {msg.distance_to_go:+.4f} m  v {msg.predicted_speed:+.3f} m/s  cmd {msg.command_velocity:+.3f} m/s"
    )
    return f"{line}  {msg.reason}" if msg.reason else line


def change_key(msg: Any) -> tuple[str, bool, str]:
    """What counts as a change of status: phase, done, and the reason with its numbers ignored."""
    return (msg.phase, bool(msg.done), _NUMBER.sub("#", msg.reason))


def check_watch(count: int | None, timeout: float | None) -> None:
    """`watch_status`'s arguments: a count >= 1, a timeout > 0 (either may be None)."""
    if count is not None and (isinstance(count, bool) or count < 1):
        raise ConfigError("count", "an integer >= 1", count)
    if timeout is not None:
        check_timeout(timeout)


def check_timeout(timeout: float) -> None:
    require_range("timeout", timeout, low=0.0, low_open=True, unit="s")


def watch_status(
    *,
    topic: str = "/nav/status",
    as_json: bool = False,
    count: int | None = None,
    timeout: float | None = None,
    echo: Callable[[str], None] = print,
) -> int:
    """Print one line per status change (phase, done or reason), or with `as_json` one JSON object
    per change with every field. Ends after `count` changes, after `timeout` seconds, or on
    SIGINT/SIGTERM (exit code 0); ToolError if no status at all arrived within `timeout`."""
    check_watch(count, timeout)
    msgs = _interfaces()
    received: list[Any] = []
    printed, seen, last = 0, 0, None
    with session("status") as s:
        s.node.create_subscription(msgs.NavStatus, topic, received.append, _reliable(100))
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        try:
            while count is None or printed < count:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                s.spin_until(lambda: bool(received), min(remaining, 3600.0))
                batch, received[:] = list(received), []
                for msg in batch:
                    seen += 1
                    key = change_key(msg)
                    if key == last:
                        continue
                    last = key
                    echo(json.dumps(status_fields(msg)) if as_json else format_status(msg))
                    printed += 1
                    if count is not None and printed >= count:
                        break
        except StopSignalError:
            return 0
    if seen == 0:
        raise ToolError(
            f"no status on {topic} within {timeout:g} s: is `f110nav ros nav` running (ROS_DOMAIN_ID={domain()})?"
        )
    return 0


# ---------------------------------------------------------------------------------------------
# goal


def check_goal(distance: float, curvature: float, timeout: float = 10.0) -> None:
    """What can be checked before asking the node: a finite distance in range, a finite curvature,
    a timeout > 0."""
    validate_goal(distance, curvature, MotionLimits(1.0, 1.0, 1.0))
    check_timeout(timeout)


def send_goal(
    distance: float,
    curvature: float = 0.0,
    *,
    topic: str = "/nav/goal",
    status_topic: str = "/nav/status",
    wait: bool = False,
    timeout: float = 10.0,
    echo: Callable[[str], None] = print,
) -> int:
    """Publish one DriveGoal once a subscriber is matched and wait until every subscriber has
    acknowledged it (reliable QoS). The curvature is checked against the receiving node's
    `max_curvature` parameter when it has one. `wait`: then wait until the status reports this
    goal done and print that status line. Exit code 0; ToolError or ConfigError otherwise."""
    check_goal(distance, curvature, timeout)
    msgs = _interfaces()
    goal, kappa = float(distance), float(curvature)
    stage = "no goal sent"
    try:
        with session("goal") as s:
            statuses: list[Any] = []
            status_sub = s.node.create_subscription(msgs.NavStatus, status_topic, statuses.append, _reliable(100))
            publisher = s.node.create_publisher(msgs.DriveGoal, topic, _reliable(10))
            if not s.spin_until(lambda: publisher.get_subscription_count() >= 1, timeout):
                raise ToolError(
                    f"no subscriber on {topic} within {timeout:g} s: is `f110nav ros nav` running"
                    f" (ROS_DOMAIN_ID={domain()})?"
                )
            receivers = _receiving_nodes(s, topic)
            _check_curvature(s, receivers, goal, kappa)
            if wait and not s.spin_until(lambda: status_sub.get_publisher_count() >= 1, timeout):
                raise ToolError(f"no status on {status_topic} within {timeout:g} s (needed for --wait)")
            publisher.publish(msgs.DriveGoal(distance=goal, curvature=kappa))
            sent, stage = time.monotonic(), "the goal was sent, not yet acknowledged"
            if not _acknowledged(s, publisher, timeout):
                raise ToolError(f"goal published on {topic} but not acknowledged within {timeout:g} s")
            to = ", ".join(receivers) if receivers else "its subscriber"
            echo(f"goal {goal:+.3f} m, curvature {kappa:+.3f} 1/m delivered on {topic} (to {to})")
            if not wait:
                return 0
            stage = "the node still drives to the goal"
            return _wait_done(s, statuses, goal, kappa, sent, status_topic, timeout, echo)
    except StopSignalError as stop:
        raise ToolError(f"interrupted by {stop}: {stage}", 128 + stop.signum) from None


def _acknowledged(s: Session, publisher: Any, timeout: float) -> bool:
    """Whether every matched subscriber acknowledged what `publisher` sent, within `timeout` [s]
    (waited in short slices, so a signal is noticed)."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if publisher.wait_for_all_acked(Duration(nanoseconds=100_000_000)):
            return True
        s.check()
    return False


def _receiving_nodes(s: Session, topic: str) -> list[str]:
    """Fully qualified names of the nodes subscribed to `topic` (waits up to 1 s for them to be named)."""

    def names() -> list[str]:
        out = []
        for info in s.node.get_subscriptions_info_by_topic(topic):
            space = info.node_namespace.rstrip("/")
            out.append(f"{space}/{info.node_name}")
        return out

    s.spin_until(lambda: bool(names()) and not any("_UNKNOWN_" in n for n in names()), 1.0)
    return [n for n in names() if "_UNKNOWN_" not in n]


def _check_curvature(s: Session, receivers: list[str], goal: float, kappa: float) -> None:
    """ConfigError if a receiving node's `max_curvature` parameter refuses `kappa` (it would drop
    the goal with only a warning in its log). Nodes without that parameter are not asked."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters

    for fqn in receivers:
        try:
            answer = s.call(GetParameters, f"{fqn}/get_parameters", GetParameters.Request(names=["max_curvature"]), 2.0)
        except ToolError:
            continue  # no parameter service: nothing to check against
        value = answer.values[0] if answer.values else None
        if value is None or value.type != ParameterType.PARAMETER_DOUBLE:
            continue
        try:
            validate_goal(goal, kappa, MotionLimits(1.0, 1.0, 1.0, max_curvature=value.double_value))
        except ConfigError as error:
            raise ConfigError(error.field, f"{error.allowed} (max_curvature of {fqn})", error.value) from None


def _wait_done(
    s: Session,
    statuses: list[Any],
    goal: float,
    kappa: float,
    sent: float,
    status_topic: str,
    timeout: float,
    echo: Callable[[str], None],
) -> int:
    """Until a status reports this goal done: print it, exit code 0."""
    taken, heard, noted = False, time.monotonic(), ""
    while True:
        s.spin_until(lambda: bool(statuses), 0.5)
        batch, statuses[:] = list(statuses), []
        now = time.monotonic()
        if batch:
            heard = now
        elif now - heard > timeout:
            raise ToolError(f"no status on {status_topic} for {timeout:g} s while waiting for the goal")
        for msg in batch:
            mine = msg.goal == goal and msg.curvature == kappa
            if mine and not msg.done:
                taken = True
            elif taken and not mine:
                raise ToolError(f"the goal was replaced by another ({msg.goal:+.3f} m) before it was done")
            if mine and msg.done and (taken or (abs(goal) <= _NO_MOTION and now - sent > _NO_MOTION_SETTLE)):
                echo(format_status(msg))
                return 0
            if mine and msg.phase in ("stale", "no_odometry") and msg.reason != noted:
                noted = msg.reason
                print(f"waiting: {msg.phase}: {msg.reason}", file=sys.stderr, flush=True)
        if not taken and now - sent > _TAKE_TIMEOUT:
            raise ToolError(
                f"the goal was delivered but {status_topic} does not show it after {_TAKE_TIMEOUT:g} s"
                " (refused? the node's log says why)"
            )


# ---------------------------------------------------------------------------------------------
# param


def parse_value(text: str) -> Any:
    """VALUE as `ros2 param set` reads it (YAML: true/false, integers, floats, lists, else a
    string), as an rcl_interfaces/ParameterValue."""
    import yaml
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rclpy.parameter import get_parameter_value

    try:
        value = get_parameter_value(text)
    except yaml.YAMLError:  # not YAML at all (`a: b: c`): a string, as intended
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=text)
    return value


_TYPE_NAMES = {
    0: "not set", 1: "bool", 2: "integer", 3: "double", 4: "string", 5: "byte array", 6: "bool array",
    7: "integer array", 8: "double array", 9: "string array",
}  # fmt: skip


def format_value(value: Any) -> str:
    """A ParameterValue as `ros2 param set` would take it back."""
    from rclpy.parameter import parameter_value_to_python

    python = parameter_value_to_python(value)
    if isinstance(python, bool):
        return "true" if python else "false"
    if isinstance(python, list):
        return json.dumps(python)
    return str(python)


def parameter(
    name: str,
    value: str | None = None,
    *,
    node: str = "f110nav_nav",
    timeout: float = 10.0,
    echo: Callable[[str], None] = print,
) -> int:
    """Get (`value` None) or set a parameter of `node` through its GetParameters / SetParameters
    services. A set prints `name = new (was old)`; a refusal is a ToolError with the node's
    reason. An integer for a double parameter is sent as a double (`ros2 param set` would send
    an integer, which the node refuses as the wrong type)."""
    check_timeout(timeout)
    if not name:
        raise ConfigError("NAME", "a parameter name", name)
    fqn = node if node.startswith("/") else f"/{node}"
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    with session("param") as s:
        try:
            current = _get(s, fqn, name, timeout, GetParameters)
            if value is None:
                echo(f"{name} = {format_value(current)} ({_TYPE_NAMES.get(current.type, current.type)})")
                return 0
            new = parse_value(value)
            if current.type == ParameterType.PARAMETER_DOUBLE and new.type == ParameterType.PARAMETER_INTEGER:
                new = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(new.integer_value))
            request = SetParameters.Request(parameters=[Parameter(name=name, value=new)])
            answer = s.call(SetParameters, f"{fqn}/set_parameters", request, timeout)
        except StopSignalError as stop:
            raise ToolError(f"interrupted by {stop}", 128 + stop.signum) from None
    result = answer.results[0]
    if not result.successful:
        raise ToolError(f"{fqn} refused {name} = {value}: {result.reason or '(no reason given)'}")
    echo(f"{name} = {format_value(new)} (was {format_value(current)})")
    return 0


def _get(s: Session, fqn: str, name: str, timeout: float, service: Any) -> Any:
    missing = (
        f"no node {fqn} answers parameter requests within {timeout:g} s: is it running"
        f" (ROS_DOMAIN_ID={domain()}), or does --node name another?"
    )
    answer = s.call(service, f"{fqn}/get_parameters", service.Request(names=[name]), timeout, missing)
    current = answer.values[0] if answer.values else None
    if current is None or current.type == 0:
        raise ToolError(f"{fqn} has no parameter {name!r}")
    return current
