"""One publisher per input: which odometry or goal messages the navigation node listens to.

A second `/odom` publisher in the same domain (another simulator, a stale driver) must not be
fused with the car's own: the node follows the first publisher it hears, ignores the others
(naming each once, as soon as discovery knows its node), and lets go of it only once it has
left the graph and no goal is under way. Pure logic on publisher ids (DDS GIDs as bytes); the
node feeds it and prints its warnings.
"""

from __future__ import annotations

from collections.abc import Callable


class SourceLock:
    """Follow one publisher of `topic`; `name(gid)` describes a publisher for a warning."""

    def __init__(self, topic: str, name: Callable[[bytes], str]) -> None:
        self.topic = topic
        self._name = name
        self.source: bytes | None = None
        self._ignored: set[bytes] = set()
        self._unwarned: dict[bytes, int] = {}  # ignored publishers not yet named: calls waited

    def accept(self, gid: bytes | None) -> bool:
        """Whether a message from `gid` is used. None (a middleware that does not tell the
        publisher) is always used. An ignored publisher is named once by `warnings`."""
        if gid is None:
            return True
        if self.source is None:
            self.source = gid
        if gid == self.source:
            return True
        if gid not in self._ignored:
            self._ignored.add(gid)
            self._unwarned[gid] = 0
        return False

    def warnings(self, *, known: Callable[[bytes], bool]) -> list[str]:
        """One line per ignored publisher not yet warned about, once `known(gid)` (discovery has
        its node's name: it lags the first message) or after three calls regardless."""
        out = []
        for gid in list(self._unwarned):
            self._unwarned[gid] += 1
            if known(gid) or self._unwarned[gid] >= 3:
                del self._unwarned[gid]
                source = "?" if self.source is None else self._name(self.source)
                out.append(f"{self.topic} has another publisher ({self._name(gid)}): ignoring it, following {source}")
        return out

    def release_if_gone(self, present: set[bytes], *, busy: bool) -> str | None:
        """Let go of a source no longer in the graph (`present`: the topic's publishers now),
        unless `busy` (a goal under way: its odometry must not switch to another car's)."""
        if self.source is None or self.source in present or busy:
            return None
        gone = self.source
        self.source = None
        self._ignored &= present
        return f"{self.topic}: {self._name(gone)} has left; following the next publisher heard"


def gid_text(gid: bytes) -> str:
    """A GID as the dotted hex `ros2 topic info -v` prints."""
    return ".".join(f"{b:02x}" for b in gid)
