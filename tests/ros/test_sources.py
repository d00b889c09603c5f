"""The source lock: the first publisher is followed, others ignored and named once."""

from __future__ import annotations

from f110nav.ros.sources import SourceLock, gid_text

A, B, C = b"\x01" * 16, b"\x02" * 16, b"\x03" * 16


def test_the_first_publisher_is_followed_and_others_named_once_when_known() -> None:
    lock = SourceLock("/odom", lambda gid: gid_text(gid)[:5])
    assert lock.accept(A) and lock.accept(None)
    assert not lock.accept(B) and not lock.accept(B) and lock.accept(A)
    assert lock.warnings(known=lambda gid: False) == []  # its node's name not discovered yet
    lines = lock.warnings(known=lambda gid: True)
    assert lines == ["/odom has another publisher (02.02): ignoring it, following 01.01"]
    assert lock.warnings(known=lambda gid: True) == []  # once
    assert not lock.accept(C)
    assert len(lock.warnings(known=lambda gid: False) + lock.warnings(known=lambda gid: False)) == 0
    assert len(lock.warnings(known=lambda gid: False)) == 1  # named after three calls regardless


def test_a_source_that_left_is_let_go_only_between_goals() -> None:
    lock = SourceLock("/odom", gid_text)
    assert lock.accept(A) and not lock.accept(B)
    assert lock.release_if_gone({A, B}, busy=False) is None  # still there
    assert lock.release_if_gone({B}, busy=True) is None  # gone, but a goal is under way
    assert lock.release_if_gone({B}, busy=False) is not None
    assert lock.accept(B) and not lock.accept(A)
