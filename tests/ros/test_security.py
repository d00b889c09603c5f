"""DDS-Security with ROS 2 from pip, measured: the wheels' rmw_fastrtps and Fast DDS are built without
the security plugins, so an SROS2 keystore cannot be used (README, "Network exposure").

A keystore is made here with openssl the way `ros2 security` lays one out (a CA that is identity
and permissions CA, an enclave certificate, governance and permissions signed with `openssl
smime`). If a future wheel carries the plugins these tests fail: then support DDS-Security
(authentication, encryption, access control on /nav/goal and the drive topic) and test that.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
pytest.importorskip(
    "f110nav_msgs.msg", reason="interfaces not built: scripts/test.sh runs `f110nav ros build-interfaces`"
)
if shutil.which("openssl") is None:  # scripts/test.sh installs it where it can
    pytest.fail("openssl is needed to make the test keystore: apt-get install openssl")

from geometry_msgs.msg import PoseStamped  # noqa: E402

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
assert ENV["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and ENV.get("ROS_DOMAIN_ID"), "see tests/conftest.py"
ENCLAVE = "/f110nav"

GOVERNANCE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules><domain_rule>
    <domains><id_range><min>0</min><max>232</max></id_range></domains>
    <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
    <enable_join_access_control>true</enable_join_access_control>
    <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
    <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
    <rtps_protection_kind>SIGN</rtps_protection_kind>
    <topic_access_rules><topic_rule>
      <topic_expression>*</topic_expression>
      <enable_discovery_protection>true</enable_discovery_protection>
      <enable_liveliness_protection>true</enable_liveliness_protection>
      <enable_read_access_control>true</enable_read_access_control>
      <enable_write_access_control>true</enable_write_access_control>
      <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
      <data_protection_kind>ENCRYPT</data_protection_kind>
    </topic_rule></topic_access_rules>
  </domain_rule></domain_access_rules>
</dds>
"""

PERMISSIONS = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions><grant name="/f110nav">
    <subject_name>CN=/f110nav</subject_name>
    <validity><not_before>2020-01-01T00:00:00</not_before><not_after>2035-01-01T00:00:00</not_after></validity>
    <allow_rule>
      <domains><id_range><min>0</min><max>232</max></id_range></domains>
      <publish><topics><topic>rt/nav/goal</topic><topic>rt/ackermann_curvature_drive</topic></topics></publish>
      <subscribe><topics><topic>*</topic></topics></subscribe>
    </allow_rule>
    <default>DENY</default>
  </grant></permissions>
</dds>
"""


def openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def make_keystore(root: Path) -> Path:
    """An SROS2-style keystore with one enclave, ENCLAVE: public/, private/, enclaves/f110nav/."""
    public, private, enclave = root / "public", root / "private", root / "enclaves" / ENCLAVE.strip("/")
    for folder in (public, private, enclave):
        folder.mkdir(parents=True)
    ca_key, ca_cert = private / "ca.key.pem", public / "ca.cert.pem"
    openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(ca_key))
    openssl(
        "req", "-new", "-x509", "-key", str(ca_key), "-out", str(ca_cert), "-days", "2", "-subj", "/CN=f110nav test CA",
        "-addext", "basicConstraints=critical,CA:true", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
    )  # fmt: skip
    for name in ("identity_ca.cert.pem", "permissions_ca.cert.pem"):
        shutil.copy(ca_cert, public / name)
        shutil.copy(ca_cert, enclave / name)
    key, request = enclave / "key.pem", enclave / "request.csr"
    openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(key))
    openssl("req", "-new", "-key", str(key), "-subj", "/CN=\\/f110nav", "-out", str(request))
    openssl(
        "x509", "-req", "-in", str(request), "-CA", str(ca_cert), "-CAkey", str(ca_key), "-CAcreateserial",
        "-days", "2", "-out", str(enclave / "cert.pem"),
    )  # fmt: skip
    for name, text in (("governance", GOVERNANCE), ("permissions", PERMISSIONS)):
        (enclave / f"{name}.xml").write_text(text)
        openssl(
            "smime", "-sign", "-text", "-in", str(enclave / f"{name}.xml"), "-out", str(enclave / f"{name}.p7s"),
            "-signer", str(ca_cert), "-inkey", str(ca_key),
        )  # fmt: skip
    return root


def test_the_pip_fast_dds_has_no_security_plugins() -> None:
    """The plugin names of DDS-Security's builtin plugins are not in the library at all."""
    libraries = sorted((Path(sys.prefix) / "lib").glob("libfastdds.so.*"))
    if not libraries:
        pytest.skip("Fast DDS is not the pip wheel's here (a ROS 2 distro): nothing to say about the wheels")
    data = Path(libraries[0]).read_bytes()
    for plugin in (b"builtin.PKI-DH", b"builtin.AES-GCM-GMAC", b"builtin.Access-Permissions"):
        assert plugin not in data, f"{plugin!r} is in {libraries[0]}: the wheel has security now"
    assert b"security is disabled" in data


def test_ros_security_enable_refuses_to_start_in_one_line(tmp_path: Path) -> None:
    keystore = make_keystore(tmp_path / "keystore")
    env = {
        **ENV, "ROS_SECURITY_KEYSTORE": str(keystore), "ROS_SECURITY_ENABLE": "true",
        "ROS_SECURITY_STRATEGY": "Enforce", "ROS_SECURITY_ENCLAVE_OVERRIDE": ENCLAVE,
    }  # fmt: skip
    for args, code in ((("status", "--timeout", "5"), 1), (("sim",), 2)):
        result = subprocess.run(
            [sys.executable, "-m", "f110nav.cli", "ros", *args],
            env=env, capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert result.returncode == code and len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
        assert "Found security directory" in result.stderr  # rcl found the enclave: the keystore is right
        assert errors[0].startswith("error: DDS could not start: error creating node: This Fast DDS version")
        assert "doesn't have the security libraries" in errors[0] and "-DSECURITY=ON" in errors[0]
        assert "ROS_SECURITY_ENABLE=true, but rmw_fastrtps from pip is built without DDS-Security" in errors[0]


def test_security_properties_in_a_fast_dds_profile_are_ignored(tmp_path: Path) -> None:
    """Asking Fast DDS itself (dds.sec.* participant properties) does not help: the participant
    starts without security and a plain one, this test, gets its data."""
    enclave = make_keystore(tmp_path / "keystore") / "enclaves" / ENCLAVE.strip("/")
    properties = {
        "dds.sec.auth.plugin": "builtin.PKI-DH",
        "dds.sec.auth.builtin.PKI-DH.identity_ca": f"file://{enclave}/identity_ca.cert.pem",
        "dds.sec.auth.builtin.PKI-DH.identity_certificate": f"file://{enclave}/cert.pem",
        "dds.sec.auth.builtin.PKI-DH.private_key": f"file://{enclave}/key.pem",
        "dds.sec.crypto.plugin": "builtin.AES-GCM-GMAC",
        "dds.sec.access.plugin": "builtin.Access-Permissions",
        "dds.sec.access.builtin.Access-Permissions.permissions_ca": f"file://{enclave}/permissions_ca.cert.pem",
        "dds.sec.access.builtin.Access-Permissions.governance": f"file://{enclave}/governance.p7s",
        "dds.sec.access.builtin.Access-Permissions.permissions": f"file://{enclave}/permissions.p7s",
    }
    entries = "".join(f"<property><name>{k}</name><value>{v}</value></property>" for k, v in properties.items())
    profile = tmp_path / "secure.xml"
    profile.write_text(
        '<?xml version="1.0"?><dds xmlns="http://www.eprosima.com"><profiles>'
        '<participant profile_name="secure" is_default_profile="true"><rtps><propertiesPolicy><properties>'
        f"{entries}</properties></propertiesPolicy></rtps></participant></profiles></dds>"
    )
    sim = subprocess.Popen(
        [sys.executable, "-m", "f110nav.cli", "ros", "sim"],
        env={**ENV, "FASTDDS_DEFAULT_PROFILES_FILE": str(profile)},
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node(f"plain_{os.getpid()}")
    poses: list[Any] = []
    node.create_subscription(PoseStamped, "/sim/true_pose", poses.append, 10)
    try:
        deadline = time.monotonic() + 30
        while not poses and time.monotonic() < deadline and sim.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert poses, "no pose from the simulator: " + (
            sim.stderr.read() if sim.poll() is not None and sim.stderr else ""
        )
    finally:
        node.destroy_node()
        sim.terminate()
        sim.communicate(timeout=15)
