"""What the DDS processes f110nav starts expose to the network, read from the kernel (`ss`).

Local mode (the default): every socket Fast DDS receives on is bound to 127.0.0.1. The only other
sockets are the two send-only sockets of the UDPv4 transport rmw_fastrtps adds in LOCALHOST mode
(0.0.0.0 and each interface's address, at ephemeral ports): nothing reads them, shown by a datagram
sent to one over loopback that stays unread. `--network` (with discovery kept on LOCALHOST here, so
no packet leaves loopback: SPDP goes to 127.0.0.1 only and there is no peer in its domain) receives
on every interface, as README's "Network exposure" says.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
pytest.importorskip(
    "f110nav_msgs.msg", reason="interfaces not built: scripts/test.sh runs `f110nav ros build-interfaces`"
)
if shutil.which("ss") is None or shutil.which("ip") is None:  # scripts/test.sh installs iproute2 where it can
    pytest.fail("ss and ip (iproute2) are needed to read the sockets: apt-get install iproute2")

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
assert ENV["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and ENV.get("ROS_DOMAIN_ID"), "see tests/conftest.py"
DOMAIN = int(ENV["ROS_DOMAIN_ID"])
ROS = [sys.executable, "-m", "f110nav.cli", "ros"]


@dataclass(frozen=True)
class Socket:
    protocol: str
    host: str
    port: int
    recv_q: int

    @property
    def loopback(self) -> bool:
        try:
            address = ipaddress.ip_address(self.host)
        except ValueError:  # "*": every address
            return False
        mapped = getattr(address, "ipv4_mapped", None)
        return bool(address.is_loopback or (mapped is not None and mapped.is_loopback))


def sockets(pid: int) -> list[Socket]:
    """Every UDP and TCP socket of process `pid`, as `ss -uanp` / `ss -tanp` show them."""
    found = []
    for protocol in ("u", "t"):
        lines = subprocess.run(["ss", f"-{protocol}anpH"], capture_output=True, text=True, check=True).stdout
        for line in lines.splitlines():
            if f"pid={pid}," not in line:
                continue
            fields = line.split()
            host, port = fields[3].rsplit(":", 1)
            host = host.strip("[]").split("%")[0]
            found.append(Socket("udp" if protocol == "u" else "tcp", host, int(port), int(fields[1])))
    return found


def interface_addresses() -> set[str]:
    """This machine's IPv4 addresses other than loopback."""
    lines = subprocess.run(["ip", "-o", "-4", "addr", "show"], capture_output=True, text=True, check=True).stdout
    addresses = {line.split()[3].split("/")[0] for line in lines.splitlines()}
    return {a for a in addresses if not ipaddress.ip_address(a).is_loopback}


def rtps_ports(domain: int) -> set[int]:
    """The ports RTPS receives on in `domain` (RTPS 9.6.1.1, Fast DDS defaults), and the
    7000-7999 range Fast DDS gives readers with unique network flows."""
    base = 7400 + 250 * domain
    unicast = {base + offset + 2 * p for p in range(120) for offset in (10, 11)}
    return {base, base + 1} | unicast | set(range(7000, 8000))


def ephemeral(port: int) -> bool:
    low, high = map(int, Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
    return low <= port <= high


def start(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*ROS, *args], env=ENV if env is None else env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def stop(process: subprocess.Popen[str]) -> tuple[str, str]:
    """SIGINT a process this test started (by its pid); its stdout and stderr."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        return process.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.communicate()


def wait_for_sockets(pid: int, ready: int, timeout: float = 30.0) -> list[Socket]:
    """The process's sockets once it has at least `ready` UDP sockets that stay (DDS is up)."""
    deadline = time.monotonic() + timeout
    previous: list[Socket] = []
    while time.monotonic() < deadline:
        now = sockets(pid)
        if len([s for s in now if s.protocol == "udp"]) >= ready and now == previous:
            return now
        previous = now
        time.sleep(0.5)
    raise AssertionError(f"process {pid} has only these sockets after {timeout:g} s: {previous}")


def exposed_beyond_loopback(pid: int) -> list[Socket]:
    return [s for s in sockets(pid) if not s.loopback]


def assert_receives_on_loopback_only(name: str, pid: int) -> None:
    every = wait_for_sockets(pid, ready=4)
    assert not [s for s in every if s.protocol == "tcp"], f"{name}: TCP sockets {every}"
    exposed = exposed_beyond_loopback(pid)
    interfaces = interface_addresses()
    # What is left: rmw_fastrtps's send sockets, one on 0.0.0.0 and one per interface address.
    assert len(exposed) <= 1 + len(interfaces), f"{name}: {exposed}"
    assert all(s.host in ({"0.0.0.0"} | interfaces) for s in exposed), f"{name}: {exposed}"
    assert len({s.host for s in exposed}) == len(exposed), f"{name}: {exposed}"
    assert not [s for s in exposed if s.port in rtps_ports(DOMAIN) or not ephemeral(s.port)], f"{name}: {exposed}"
    # Nothing reads them: a datagram sent to the 0.0.0.0 one (over loopback) stays in its queue.
    for wildcard in (s for s in exposed if s.host == "0.0.0.0"):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.sendto(b"f110nav: is anyone reading?", ("127.0.0.1", wildcard.port))
        time.sleep(1.0)
        queued = [s for s in sockets(pid) if (s.host, s.port) == (wildcard.host, wildcard.port)]
        assert queued and queued[0].recv_q > 0, f"{name}: {wildcard} was read: it is not send-only"


def test_local_mode_nodes_and_tools_receive_on_loopback_only() -> None:
    """The acceptance check of issue 12 (`ss -uanp` during a local-mode run), on a driving graph."""
    sim, nav = start("sim"), start("nav", "--goal", "1.0", "--rate", "40")
    status = start("status", "--timeout", "60")
    try:
        assert status.stdout is not None and status.stdout.readline(), stop(status)[1]  # the graph is up
        for name, process in (("ros sim", sim), ("ros nav", nav), ("ros status", status)):
            assert_receives_on_loopback_only(name, process.pid)
        # Shared memory is live (same-host data goes through it): its port segments are mapped.
        for process in (sim, nav):
            maps = Path(f"/proc/{process.pid}/maps").read_text()
            assert "/dev/shm/fastdds_port" in maps
    finally:
        for process in (status, nav, sim):
            stop(process)
    assert nav.returncode == 0 and sim.returncode == 0


def test_without_the_profile_fast_dds_receives_on_every_interface(tmp_path: Path) -> None:
    """What the profile prevents (and that the check above sees it): a profile file of your own
    without the loopback transport leaves Fast DDS's receive sockets on 0.0.0.0."""
    own = tmp_path / "own_profile.xml"
    own.write_text('<?xml version="1.0"?>\n<dds xmlns="http://www.eprosima.com"><profiles/></dds>\n')
    sim = start("sim", env={**ENV, "FASTDDS_DEFAULT_PROFILES_FILE": str(own)})
    try:
        wait_for_sockets(sim.pid, ready=4)
        wide = [s for s in exposed_beyond_loopback(sim.pid) if s.port in rtps_ports(DOMAIN)]
        assert {s.host for s in wide} == {"0.0.0.0"} and len(wide) >= 2, wide
    finally:
        stop(sim)


def test_network_mode_receives_on_every_interface_as_documented() -> None:
    """`--network` drops the loopback profile: Fast DDS's receive sockets (discovery and user data,
    unicast) are on 0.0.0.0. Discovery stays LOCALHOST (kept from the environment, and said so) in
    a domain nobody else uses: nothing is sent beyond loopback."""
    domain = 1 + (DOMAIN + 49) % 101  # 1-101 as in tests/conftest.py, 50 away from this run's
    env = {**ENV, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    nav = start("nav", "--network", env=env)
    try:
        wait_for_sockets(nav.pid, ready=4)
        base = 7400 + 250 * domain
        wide = {s.port for s in exposed_beyond_loopback(nav.pid) if s.host == "0.0.0.0"}
        participant = [p for p in range(120) if {base + 10 + 2 * p, base + 11 + 2 * p} <= wide]
        assert participant, f"no discovery + data unicast ports on 0.0.0.0 in {sorted(wide)}"
        assert base not in wide  # no multicast discovery port: LOCALHOST discovery was kept
    finally:
        _, err = stop(nav)
    assert nav.returncode == 0, err
    kept = "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST from the environment is kept (discovery: LOCALHOST)"
    assert f"warning: --network: {kept}" in err
