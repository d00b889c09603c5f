"""Build the ROS 2 interface packages f110nav speaks, when the environment lacks them.

ROS 2 from pip has no amrl_msgs, ackermann_msgs or tf2_msgs, and dynamic message types have no
Python API, so real interface packages are generated from the `.msg` files in `interfaces/`
with cmake and the rosidl generators (about 20 s each on 2 cores) and installed into the active
environment. A package that already imports (a ROS 2 distro provides it) is left alone.
"""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Callable
from pathlib import Path

#: The packages, in build order.
PACKAGES = ("amrl_msgs", "ackermann_msgs", "tf2_msgs", "f110nav_msgs")
#: Where the pip wheels' CMake files think Python lives (the wheel builder's machine).
_WHEEL_PYTHON = "/opt/python/cp311-cp311"


class InterfaceBuildError(RuntimeError):
    """A package could not be built; the message says which step failed and why."""


def interface_sources() -> Path:
    """The `interfaces/` folder: $F110NAV_INTERFACES, or the one packaged with f110nav."""
    override = os.environ.get("F110NAV_INTERFACES")
    candidates = [Path(override)] if override else []
    candidates.append(Path(__file__).resolve().parents[1] / "interfaces")
    for folder in candidates:
        if (folder / "amrl_msgs" / "package.xml").is_file():
            return folder
    raise InterfaceBuildError("interfaces/ not found: set F110NAV_INTERFACES to the folder with amrl_msgs/")


#: The package that is f110nav's own: an installed build older than its `.msg` files is rebuilt.
_OWN = "f110nav_msgs"


def missing_packages() -> list[str]:
    """Interface packages that do not import in this environment, and f110nav's own if a message
    lacks a field its `.msg` file now has (built by an older f110nav)."""
    missing = []
    for name in PACKAGES:
        try:
            module = importlib.import_module(f"{name}.msg")
        except ImportError:
            missing.append(name)
            continue
        if name == _OWN and _stale(module, interface_sources() / name / "msg"):
            missing.append(name)
    return missing


def _stale(module: object, folder: Path) -> bool:
    """Whether a message of `module` lacks a field declared in its `.msg` file in `folder`."""
    for path in sorted(folder.glob("*.msg")):
        declared = set()
        for line in path.read_text(encoding="utf-8").splitlines():
            words = line.split("#", 1)[0].split()
            if len(words) >= 2 and "=" not in line.split("#", 1)[0]:
                declared.add(words[1])
        message = getattr(module, path.stem, None)
        if message is None or not declared <= set(message.get_fields_and_field_types()):
            return True
    return False


def ensure_interfaces(*, prefix: Path | None = None, log: Callable[[str], None] = print) -> list[str]:
    """Build and install every missing package into `prefix` (default: this Python's prefix)."""
    missing = missing_packages()
    if not missing:
        log("interfaces: all present and current (" + ", ".join(PACKAGES) + ")")
        return []
    for tool in ("cmake", "c++"):
        if shutil.which(tool) is None:
            raise InterfaceBuildError(f"{tool} is needed to build {', '.join(missing)} (apt-get install cmake g++)")
    prefix = Path(sys.prefix) if prefix is None else prefix
    _repoint_wheel_cmake(prefix / "share")
    sources = interface_sources()
    env = {**os.environ, "AMENT_PREFIX_PATH": _prefix_path(prefix)}
    with tempfile.TemporaryDirectory(prefix="f110nav-interfaces-") as build_root:
        for name in missing:
            log(f"interfaces: building {name} into {prefix}")
            build = Path(build_root) / name
            _run(
                [
                    "cmake", "-S", str(sources / name), "-B", str(build),
                    f"-DCMAKE_PREFIX_PATH={prefix}", f"-DCMAKE_INSTALL_PREFIX={prefix}",
                    f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF",
                ],
                env, name, "configure",
            )  # fmt: skip
            _run(["cmake", "--build", str(build), "-j", str(os.cpu_count() or 2)], env, name, "build")
            _run(["cmake", "--install", str(build)], env, name, "install")
    importlib.invalidate_caches()
    for name in missing:  # a rebuilt package must be imported afresh
        for module in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
            del sys.modules[module]
    still = missing_packages()
    if still:
        raise InterfaceBuildError(f"built but still not importable: {', '.join(still)} (restart Python?)")
    return missing


def _prefix_path(prefix: Path) -> str:
    existing = os.environ.get("AMENT_PREFIX_PATH", "")
    return os.pathsep.join(p for p in (str(prefix), existing) if p)


def _repoint_wheel_cmake(share: Path) -> None:
    """The wheels' exported CMake files hard-code the wheel builder's Python; point them here."""
    import numpy

    replacements = {
        f"{_WHEEL_PYTHON}/lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
        f"{_WHEEL_PYTHON}/include/python3.11": sysconfig.get_paths()["include"],
    }
    if not share.is_dir():
        return
    for path in share.rglob("*.cmake"):
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
        if _WHEEL_PYTHON not in text:
            continue
        for old, new in replacements.items():
            text = text.replace(old, new)
        path.write_text(text, encoding="utf-8", errors="surrogateescape")


def _run(command: list[str], env: dict[str, str], package: str, step: str) -> None:
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-15:])
        raise InterfaceBuildError(f"{package}: cmake {step} failed:\n{tail}")
