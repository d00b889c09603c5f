"""The command history and the prediction through it, against a brute-force reference."""

from __future__ import annotations

import bisect
import random

import pytest

from f110nav.core.prediction import TIME_EPS, CommandHistory, SentCommand, predict, predict_perturbed
from f110nav.core.speed_loop import FirstOrder, Ideal, RateLimited, SpeedLoop


def _in_effect_and_after(log: list[tuple[float, float]], time: float) -> list[tuple[float, float]]:
    """The reference: the command in effect at `time` (if any) and every later one."""
    times = [t for t, _ in log]
    first = bisect.bisect_right(times, time + TIME_EPS) - 1
    return log[max(first, 0) :]


def test_commands_since_matches_the_reference_through_pruning_and_compaction() -> None:
    rng = random.Random(3)
    history = CommandHistory(horizon=0.05)
    log: list[tuple[float, float]] = []
    query = 0.0
    for i in range(2000):  # far past the 256 entries after which the list is compacted
        t = i * 0.01
        v = rng.uniform(-2.0, 2.0)
        history.record(t, v)
        log.append((t, v))
        if i % 7 == 0:
            query = max(query, t - rng.uniform(0.0, 0.04))  # queries move forward, within the horizon
            got = [(c.effect_time, c.velocity) for c in history.commands_since(query)]
            assert got == _in_effect_and_after(log, query), i
    assert len(history._times) < 600  # compacted, not grown without bound


def test_all_zero_since_matches_the_reference_through_replace_clear_and_compaction() -> None:
    # The one-comparison answer against the commands themselves: zero runs that start, end,
    # are made or broken by replace_last, cleared, and compacted past 256 entries.
    rng = random.Random(5)
    history = CommandHistory(horizon=0.05)
    log: list[tuple[float, float]] = []
    query = 0.0
    answers = set()
    for i in range(3000):
        t = i * 0.01
        v = 0.0 if rng.random() < 0.7 else rng.choice([-1.0, 0.5, -0.0])
        history.record(t, v)
        log.append((t, v))
        if rng.random() < 0.1:
            v = rng.choice([0.0, 0.7])
            history.replace_last(v)
            log[-1] = (t, v)
        if i == 1500:
            history.clear()
            log.clear()
            query = t
        query = max(query, t - rng.uniform(0.0, 0.04))
        expected = all(u == 0.0 for _, u in _in_effect_and_after(log, query))
        assert history.all_zero_since(query) is expected, i
        answers.add(expected)
    assert answers == {True, False}
    assert len(history._times) < 600


def test_known_at_and_the_exact_effect_time() -> None:
    history = CommandHistory(horizon=10.0)
    assert not history.known_at(1.0)
    history.record(1.0, 0.5)
    assert history.known_at(1.0) and history.known_at(2.0)
    assert not history.known_at(1.0 - 10 * TIME_EPS)
    assert [c.velocity for c in history.commands_since(1.0)] == [0.5]  # in effect at its own time
    assert history.commands_since(0.5) == [SentCommand(1.0, 0.5)]


def test_replace_last_changes_the_newest_command_only() -> None:
    history = CommandHistory(horizon=10.0)
    history.replace_last(3.0)  # nothing recorded yet: nothing to replace
    assert history.commands_since(0.0) == []
    history.record(0.0, 1.0)
    history.record(1.0, 2.0)
    history.replace_last(3.0)
    assert history.commands_since(0.0) == [SentCommand(0.0, 1.0), SentCommand(1.0, 3.0)]


def test_retime_moves_every_effect_time_and_sets_the_horizon() -> None:
    history = CommandHistory(horizon=10.0)
    history.record(0.0, 1.0)
    history.record(1.0, 2.0)
    history.retime(0.5, horizon=0.1)
    assert history.commands_since(0.0) == [SentCommand(0.5, 1.0), SentCommand(1.5, 2.0)]
    history.record(3.0, 0.0)
    history.commands_since(3.0)  # prunes what lies more than 0.1 s before the one in effect
    assert history.commands_since(0.0) == [SentCommand(1.5, 2.0), SentCommand(3.0, 0.0)]
    history.retime(-0.5)  # the horizon stays
    assert history.commands_since(0.0)[0] == SentCommand(1.0, 2.0)


def test_clear_forgets_everything() -> None:
    history = CommandHistory(horizon=10.0)
    history.record(0.0, 1.0)
    history.clear()
    assert history.commands_since(0.0) == [] and not history.known_at(5.0)
    history.record(2.0, 1.0)
    assert history.commands_since(2.0) == [SentCommand(2.0, 1.0)]


@pytest.mark.parametrize("loop", [Ideal(), RateLimited(4.0)], ids=["ideal", "rate_limited"])
def test_predict_takes_a_command_from_its_effect_time_and_not_before(loop: SpeedLoop) -> None:
    history = CommandHistory(horizon=10.0)
    history.record(1.0, 1.0)
    # A command acting at `until` itself acts after it.
    assert predict(position=0.0, speed=0.0, measured_at=0.0, until=1.0, history=history, loop=loop) == (0.0, 0.0)
    s, v = predict(position=0.0, speed=0.0, measured_at=0.0, until=3.0, history=history, loop=loop)
    if isinstance(loop, Ideal):
        assert (s, v) == pytest.approx((2.0, 1.0))
    else:  # 0.25 s to reach 1 m/s at 4 m/s^2: 0.125 m on the way
        assert (s, v) == pytest.approx((2.0 - 0.125, 1.0))
    # Measured exactly when the command took effect: it acts from there.
    s, v = predict(position=0.0, speed=1.0, measured_at=1.0, until=2.0, history=history, loop=loop)
    assert (s, v) == pytest.approx((1.0, 1.0))
    # Before any command the measured speed holds.
    assert predict(position=0.5, speed=2.0, measured_at=-1.0, until=0.0, history=history, loop=loop) == pytest.approx(
        (2.5, 2.0)
    )


@pytest.mark.parametrize(
    "loop", [RateLimited(3.0), FirstOrder(0.15, 0.1, 6.0), FirstOrder(0.1, 0.3, 4.0, rest_gain=0.3)]
)
def test_predict_perturbed_is_two_predictions(loop: SpeedLoop) -> None:
    """The estimator linearises with predict_perturbed: it must give exactly what two
    `predict` calls give, before the first command too (each lane holds its own speed)."""
    rng = random.Random(11)
    history = CommandHistory(horizon=10.0)
    for i in range(40):
        history.record(0.5 + i * 0.05, rng.uniform(-2.0, 2.0))
    for _ in range(200):
        start = rng.uniform(0.0, 2.4)
        until = start + rng.choice([0.0, 0.01, 0.05, rng.uniform(0.0, 0.6)])
        speed, other = rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0)

        def at(v: float, start: float = start, until: float = until) -> tuple[float, float]:
            return predict(position=0.3, speed=v, measured_at=start, until=until, history=history, loop=loop)

        lanes = predict_perturbed(
            position=0.3, speed=speed, perturbed_speed=other, measured_at=start, until=until, history=history, loop=loop
        )
        assert lanes == (at(speed), at(other))
