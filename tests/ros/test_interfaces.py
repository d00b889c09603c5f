"""The interface builder rebuilds f110nav's own messages when the installed build is older."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from f110nav.ros.interfaces import _stale, interface_sources


class _Message:
    def __init__(self, fields: list[str]) -> None:
        self._fields = fields

    def get_fields_and_field_types(self) -> dict[str, str]:
        return dict.fromkeys(self._fields, "float64")


def _write(folder: Path) -> None:
    (folder / "Status.msg").write_text(
        "# a comment line\nstd_msgs/Header header\nfloat64 goal  # m\nuint8 IDLE=0\nbool done\n", encoding="utf-8"
    )


def test_a_message_lacking_a_declared_field_is_stale(tmp_path: Path) -> None:
    _write(tmp_path)
    current = SimpleNamespace(Status=_Message(["header", "goal", "done"]))
    older = SimpleNamespace(Status=_Message(["header", "goal"]))
    assert not _stale(current, tmp_path)
    assert _stale(older, tmp_path)
    assert _stale(SimpleNamespace(), tmp_path)  # the message itself is missing


def test_the_installed_f110nav_msgs_is_current() -> None:
    import f110nav_msgs.msg

    assert not _stale(f110nav_msgs.msg, interface_sources() / "f110nav_msgs" / "msg")
