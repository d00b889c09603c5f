"""The estimator and Navigation on faulty odometry: gaps, stalls, jumps, jitter, fuzz."""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav import Latency, MotionLimits, Navigation, Phase
from f110nav.core.estimator import ArcEstimator, EstimatorConfig, StampClock, Verdict
from f110nav.core.prediction import CommandHistory
from f110nav.core.speed_loop import FirstOrder, Ideal, RateLimited
from f110nav.sim import OdometryErrors, OdometryFaults, load_car, navigation_for, run_drive

LIMITS = MotionLimits(1.0, 4.0, 4.0)


def noisy_real_car(**faults: float) -> object:
    return load_car("real-car").with_changes(
        odometry=OdometryErrors(position_noise=0.002, heading_noise=0.002, speed_noise=0.02, scale_error=0.025),
        faults=OdometryFaults(**faults),
    )


def test_stamp_clock_removes_jitter_from_a_steady_stream() -> None:
    rng = np.random.default_rng(0)
    clock = StampClock()
    errors = []
    for k in range(400):
        if rng.random() < 0.05:
            continue  # dropped
        true = 3.0 + 0.025 * k
        smoothed = clock.correct(true + rng.uniform(-0.01, 0.01))
        if k > 100:
            errors.append(smoothed - true)
    assert np.std(errors) < 0.0015  # from 5.8 ms of jitter


def test_stamp_clock_passes_an_irregular_stream_through() -> None:
    clock = StampClock()
    stamps = np.cumsum(np.random.default_rng(1).uniform(0.005, 0.06, size=60))
    out = [clock.correct(t) for t in stamps]
    assert np.max(np.abs(np.array(out[10:]) - stamps[10:])) < 0.06


def ticked_stamps(rng: np.random.Generator, count: int) -> np.ndarray:
    """simulator.cc's publication times: the first 5 ms tick (waking up to 0.1 ms late) more
    than 1/40 s after the last one, so 25 or 30 ms apart: exact, but irregular within bounds."""
    stamps: list[float] = []
    last, k = -1.0, 0
    while len(stamps) < count:
        tick = 0.005 * k + float(rng.uniform(0.0, 1e-4))
        k += 1
        if tick - last > 0.025:
            stamps.append(tick)
            last = tick
    return np.array(stamps)


def test_stamp_clock_keeps_exact_ticked_stamps_once_the_motion_shows_they_are_exact() -> None:
    """The UT simulator's stamps look like jitter on a 28 ms clock; smoothing them moved the
    learner's measurements by milliseconds (6 mm at 1.2 m/s). The motion (position vs speed
    between messages) shows which clock the odometry keeps."""
    stamps = ticked_stamps(np.random.default_rng(2), 300)
    speed = 1.5
    stamps_only = StampClock()
    out_stamps = [stamps_only.correct(float(t)) for t in stamps]
    assert np.max(np.abs(np.array(out_stamps) - stamps)) > 1e-3  # stamps alone: smoothed, wrongly
    # ... and one 1 m jump of the odometry frame, wherever it falls, does not decide it (its
    # mismatch, a metre under either clock, would outweigh 400 messages of timing). A 30, 30,
    # 25 ms pattern: stamps that always look jittered on a steady clock, yet are exact.
    stamps = np.cumsum(np.tile([0.030, 0.030, 0.025], 100))
    for jump_at in range(150, 162):
        clock = StampClock()
        positions = speed * stamps + np.where(np.arange(len(stamps)) >= jump_at, 1.0, 0.0)
        out = [clock.correct(float(t), position=float(p), speed=speed) for t, p in zip(stamps, positions, strict=True)]
        assert np.max(np.abs(np.array(out[20:]) - stamps[20:])) == 0.0, jump_at
        assert not clock.smoothing and clock.jitter == 0.0


def test_stamp_clocks_motion_test_is_a_running_mean_of_each_clocks_mismatch() -> None:
    """Between consecutive messages, the position's change less the mean speed times the time
    between them, under the stamps and under the smoothed times: running means of their squares
    (weight 1 / min(n, 32)), over pairs where either message moves at 5 cm/s or more, in stamp
    order, leaving out a pair off by more than 5 cm under both (an odometry jump)."""
    rng = np.random.default_rng(8)
    clock, twin = StampClock(), StampClock()  # the twin gives the smoothed times alone
    samples, mismatch_raw, mismatch_smooth = 0, 0.0, 0.0
    last: tuple[float, float, float, float] | None = None
    for k in range(120):
        true = 2.0 + 0.025 * k
        speed = 0.0 if k < 10 else (0.03 if k < 20 else 1.2 + 0.3 * math.sin(0.1 * k))
        position = 1.2 * true + (1.0 if k >= 70 else 0.0) + float(rng.normal(0.0, 0.001))
        stamp = true + float(rng.uniform(-0.004, 0.004))
        smoothed = twin._smoothed(stamp)
        clock.correct(stamp, position=position, speed=speed)
        previous, last = last, (stamp, smoothed, position, speed)
        if previous is not None and max(abs(speed), abs(previous[3])) >= 0.05 and stamp > previous[0]:
            mean_speed, moved = 0.5 * (speed + previous[3]), position - previous[2]
            raw = moved - mean_speed * (stamp - previous[0])
            smooth = moved - mean_speed * (smoothed - previous[1])
            if min(abs(raw), abs(smooth)) <= 0.05:
                samples += 1
                weight = 1.0 / min(samples, 32)
                mismatch_raw += (raw * raw - mismatch_raw) * weight
                mismatch_smooth += (smooth * smooth - mismatch_smooth) * weight
        assert clock._motion_samples == samples, k
        assert (clock._mismatch_raw, clock._mismatch_smooth) == pytest.approx((mismatch_raw, mismatch_smooth), rel=1e-9)
    assert 60 < samples < 110  # the slow start and the jump left out


def test_stamp_clock_still_smooths_jittered_stamps_of_a_moving_car() -> None:
    rng = np.random.default_rng(3)
    clock = StampClock()
    speed, errors = 2.0, []
    for k in range(400):
        true = 3.0 + 0.025 * k
        jump = 1.0 if k >= 200 else 0.0  # the odometry frame jumps by 1 m once
        smoothed = clock.correct(true + float(rng.uniform(-0.01, 0.01)), position=speed * true + jump, speed=speed)
        if k > 100:
            errors.append(smoothed - true)
    assert clock.smoothing
    assert np.std(errors) < 0.0015  # from 5.8 ms of jitter


def test_estimator_rejects_an_outlier_and_reports_a_jump() -> None:
    history = CommandHistory(horizon=5.0)
    history.record(0.0, 1.0)
    est = ArcEstimator(EstimatorConfig(regular_stamps=False), Ideal(), jump_threshold=0.3)
    for k in range(20):
        t = 0.025 * k
        assert est.update(t, 1.0 * t, 1.0, history) is Verdict.ACCEPTED
    assert est.update(0.5, 0.5 + 0.4, 1.0, history) is Verdict.OUTLIER  # a single wild value
    assert est.update(0.525, 0.525, 1.0, history) is Verdict.ACCEPTED
    assert est.update(0.55, 0.55 + 1.0, 1.0, history) is Verdict.OUTLIER
    assert est.update(0.575, 0.575 + 1.0, 1.0, history) is Verdict.JUMP  # confirmed by the next: a jump
    assert est.jump_size == pytest.approx(1.0, abs=1e-3)
    assert est.jump_position == pytest.approx(0.575, abs=1e-3)


def test_a_persistent_disagreement_below_the_jump_threshold_is_model_error_not_a_jump() -> None:
    """The car runs 10 % faster than the model says: the offset grows message by message. That
    is followed (after one rejected message), never re-anchored on."""
    history = CommandHistory(horizon=50.0)
    history.record(0.0, 1.0)
    est = ArcEstimator(EstimatorConfig(regular_stamps=False), Ideal(), jump_threshold=0.3)
    verdicts = []
    for k in range(200):
        t = 0.025 * k
        verdicts.append(est.update(t, 1.1 * t, 1.1, history))
    assert Verdict.JUMP not in verdicts
    assert verdicts.count(Verdict.OUTLIER) <= 2
    assert est.estimate().position == pytest.approx(1.1 * 0.025 * 199, abs=0.005)


def test_estimator_beats_raw_odometry_on_a_noisy_car() -> None:
    car = noisy_real_car(drop_rate=0.05, stamp_jitter=0.01)
    errors: dict[bool, list[float]] = {True: [], False: []}
    for seed in range(12):
        for raw in (False, True):
            nav = navigation_for(car, LIMITS, 20.0, raw=raw)  # type: ignore[arg-type]
            result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=seed)  # type: ignore[arg-type]
            errors[raw].append(abs(result.final_error_m))
            if not raw:
                assert result.completed
    assert float(np.percentile(errors[False], 90)) <= 3e-3
    assert np.median(errors[False]) < np.median(errors[True])


def test_a_half_second_gap_mid_drive_does_not_overshoot() -> None:
    car = noisy_real_car(stall_time=1.0, stall_duration=0.5)
    nav = navigation_for(car, LIMITS, 20.0)  # type: ignore[arg-type]
    result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=3)  # type: ignore[arg-type]
    assert "stale" in result.control.phase
    assert result.travel.max() <= 2.0 + 3e-3
    assert result.completed and abs(result.final_error_m) <= 3e-3


def test_a_stalled_stream_stops_the_car_in_time_and_the_drive_resumes() -> None:
    car = load_car("ut-automata").with_changes(faults=OdometryFaults(stall_time=0.8, stall_duration=1.0))
    nav = navigation_for(car, LIMITS, 20.0)
    result = run_drive(nav, car, distance=3.0, limits=LIMITS, control_rate=20.0)
    ctl = result.control
    last_message = 0.8 - 0.025  # newest odometry before the stall
    zero_from = next(t for t, p in zip(ctl.t, ctl.phase, strict=True) if p == "stale")
    assert zero_from - last_message <= 0.25 + 0.05 + 1e-9  # within the timeout (+ one period)
    stale = [v for v, p in zip(ctl.velocity, ctl.phase, strict=True) if p == "stale"]
    assert stale and all(v == 0.0 for v in stale)
    assert result.completed and abs(result.final_error_m) <= 1e-3  # resumed and finished


def test_a_one_metre_jump_is_absorbed_without_a_lurch(caplog: pytest.LogCaptureFixture) -> None:
    car = load_car("real-car").with_changes(faults=OdometryFaults(jump_time=1.0, jump_x=1.0))
    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        nav = navigation_for(car, LIMITS, 20.0)
        result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=1)
    assert nav.jumps == 1
    assert any("jumped" in r.getMessage() for r in caplog.records)
    # No lurch: the commands are those of the same drive without the jump, within noise.
    calm_car = load_car("real-car")
    calm = run_drive(
        navigation_for(calm_car, LIMITS, 20.0), calm_car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=1
    )
    n = min(len(calm.control.velocity), len(result.control.velocity))
    assert np.max(np.abs(np.subtract(calm.control.velocity[:n], result.control.velocity[:n]))) < 0.05
    assert not [v for v in result.violations if "accel" in v or "decel" in v]
    assert abs(result.final_error_m) <= 3e-3
    # The raw path, for contrast, takes the jump at face value.
    raw = run_drive(navigation_for(car, LIMITS, 20.0, raw=True), car, distance=2.0, limits=LIMITS, control_rate=20.0)
    assert abs(raw.final_error_m) > 0.1


odometry = st.fixed_dictionaries(
    {
        "x": st.one_of(st.floats(-1e3, 1e3), st.sampled_from([math.nan, math.inf])),
        "y": st.floats(-1e3, 1e3),
        "theta": st.floats(-4.0, 4.0),
        "v": st.one_of(st.floats(-20.0, 20.0), st.just(math.nan)),
        "dt": st.floats(-0.05, 0.2),
    }
)
events = st.lists(
    st.one_of(odometry, st.tuples(st.floats(-30.0, 30.0), st.floats(-1.0, 1.0))), min_size=1, max_size=120
)


@settings(max_examples=300, deadline=None)
@given(events=events, raw=st.booleans())
def test_fuzz_never_yields_a_non_finite_or_out_of_limit_command(
    events: list[dict[str, float] | tuple[float, float]], raw: bool
) -> None:
    nav = Navigation(LIMITS, Latency(0.02, 0.05), 20.0, estimator=None if raw else EstimatorConfig())
    stamp, now = 0.0, 0.0
    curvature = 0.0
    for event in events:
        if isinstance(event, tuple):
            nav.set_goal(*event)
            curvature = event[1]
        else:
            stamp += event["dt"]
            nav.update_odometry(
                loc=(event["x"], event["y"]), angle=event["theta"], vel=(event["v"], 0.0), ang_vel=0.0, stamp=stamp
            )
        now = max(now + 0.05, stamp)
        cmd = nav.run(now=now)
        assert math.isfinite(cmd.velocity) and math.isfinite(cmd.curvature)
        assert abs(cmd.velocity) <= LIMITS.max_speed + 1e-9
        assert cmd.curvature == curvature
        assert nav.status.phase in set(Phase)


ESTIMATOR_RANGES = {  # field: (lowest, highest, how the message spells the range)
    "position_noise": (1e-6, 1.0, "[1e-06, 1] m"),
    "speed_noise": (0.0, 1.0, "[0, 1]"),
    "speed_noise_floor": (1e-6, 1.0, "[1e-06, 1] m/s"),
    "stamp_jitter": (0.0, 0.1, "[0, 0.1] s"),
    "process_noise": (1e-6, 100.0, "[1e-06, 100] m/s/sqrt(s)"),
    "gate": (2.0, 100.0, "[2, 100] sigma"),
    "min_gate": (0.0, 10.0, "[0, 10] m"),
}


@pytest.mark.parametrize("name", sorted(ESTIMATOR_RANGES))
def test_every_estimator_setting_takes_its_range_and_refuses_beyond_it_by_name(name: str) -> None:
    from f110nav.errors import ConfigError

    low, high, spelled = ESTIMATOR_RANGES[name]
    for inside in (low, high):
        setting: dict[str, Any] = {name: inside}
        assert getattr(EstimatorConfig(**setting), name) == inside
    for outside in (high * 1.01 + 1e-9, low - max(abs(low) * 0.01, 1e-9), math.nan):
        setting = {name: outside}
        with pytest.raises(ConfigError) as refused:
            EstimatorConfig(**setting)
        assert str(refused.value) == f"estimator.{name} must be a finite number in {spelled}, got {outside}"


def test_regular_stamps_is_a_yes_or_no() -> None:
    from f110nav.errors import ConfigError

    with pytest.raises(ConfigError, match=r"^estimator.regular_stamps must be true or false, got 1$"):
        EstimatorConfig(regular_stamps=1)  # type: ignore[arg-type]


def test_the_estimate_states_its_own_uncertainty_and_narrows_as_measurements_agree() -> None:
    """Before any odometry there is no estimate time; the first message sets the uncertainty to
    that message's own noise, position and speed alike, uncorrelated (so position noise does not
    move the speed); steady agreeing messages narrow both."""
    history = CommandHistory(horizon=50.0)
    history.record(0.0, 1.0)
    loop = FirstOrder(0.1, 0.1, 10.0)  # a lagging loop carries the speed's error into the position
    est = ArcEstimator(EstimatorConfig(regular_stamps=False, stamp_jitter=0.004), loop)
    assert not est.initialised and math.isnan(est.estimate().time)
    est.update(0.0, 0.0, 1.0, history)
    first = est.estimate()
    assert first.time == 0.0 and (first.position, first.speed) == (0.0, 1.0)
    assert first.position_std == pytest.approx(math.sqrt(est.noise.position_var + (1.0 * 0.004) ** 2), rel=1e-12)
    assert first.speed_std == pytest.approx(math.sqrt(est.noise.speed_var(1.0)), rel=1e-12)
    for k in range(1, 40):
        est.update(0.025 * k, 0.025 * k + 0.0005 * (-1) ** k, 1.0, history)  # half a millimetre of noise
        assert est.estimate().speed == pytest.approx(1.0, abs=0.05)  # a tenth of the noise, not a jump
    later = est.estimate()
    assert 0.0 < later.position_std < 0.8 * first.position_std
    assert 0.0 < later.speed_std < 0.8 * first.speed_std


def test_a_car_come_to_rest_forgets_the_models_bias_and_averages_the_odometry() -> None:
    """The model's prediction ran 10 mm ahead of the car and the filter trusted it; once the car
    stands under zero commands the estimate follows the odometry from the first message there
    (0.1 mm off), where a filter that kept trusting its model stayed 7-9 mm off for five."""
    history = CommandHistory(horizon=50.0)
    history.record(0.0, 1.0)
    history.record(1.0, 0.0)  # ideal loop: stopped at 1.0 m from t = 1 s on, in the model
    est = ArcEstimator(EstimatorConfig(regular_stamps=False, process_noise=1e-4), Ideal())
    for k in range(41):  # odometry agrees with the model while driving...
        est.update(0.025 * k, 0.025 * k, 1.0, history)
    est.update(0.025 * 41, 0.990, 0.0, history)  # ...and stands 10 mm short of it
    assert est.estimate().position == pytest.approx(0.990, abs=0.5e-3)  # 9.3 mm off without forgetting
    for k in range(42, 120):
        est.update(0.025 * k, 0.990, 0.0, history)
    assert est.estimate().position == pytest.approx(0.990, abs=0.1e-3)


def test_an_offset_below_a_jump_is_one_outlier_then_followed() -> None:
    """The odometry moves 0.1 m (beyond the gate, below the 0.3 m jump threshold) and stays
    there: the first such message is an outlier, the second says the model is off, and from it
    the estimate follows the odometry (position at once, the speed within a few messages)."""
    history = CommandHistory(horizon=50.0)
    history.record(0.0, 1.0)
    est = ArcEstimator(EstimatorConfig(regular_stamps=False), Ideal(), jump_threshold=0.3)
    for k in range(40):
        assert est.update(0.025 * k, 0.025 * k, 1.0, history) is Verdict.ACCEPTED
    verdicts = [est.update(0.025 * k, 0.025 * k + 0.1, 1.0, history) for k in range(40, 42)]
    assert verdicts == [Verdict.OUTLIER, Verdict.ACCEPTED]
    assert est.estimate().position == pytest.approx(0.025 * 41 + 0.1, abs=2e-3)
    for k in range(42, 60):
        assert est.update(0.025 * k, 0.025 * k + 0.1, 1.0, history) is Verdict.ACCEPTED
    settled = est.estimate()
    assert settled.position == pytest.approx(0.025 * 59 + 0.1, abs=1e-3)
    assert settled.speed == pytest.approx(1.0, abs=0.02)


def test_the_estimator_times_messages_by_its_stamp_clock_and_the_motion() -> None:
    """`ArcEstimator.smooth_time` is its stamp clock's `correct` with what the message
    measured: exact stamps in a 30, 30, 25 ms pattern (which always look jittered on a steady
    clock) are kept exact once the motion shows it; the stamps alone would be smoothed; with
    regular_stamps=False there is no clock and every stamp is taken as it is. Jittered stamps
    of a steady clock are smoothed, their jitter measured (uniform +-10 ms: 5.8 ms std)."""
    stamps = np.cumsum(np.tile([0.030, 0.030, 0.025], 100))
    speed = 1.5
    est = ArcEstimator(EstimatorConfig(), Ideal())
    assert est.clock is not None
    out = [est.smooth_time(float(t), speed * float(t), speed) for t in stamps]
    assert np.max(np.abs(np.array(out[20:]) - stamps[20:])) == 0.0 and est.clock.jitter == 0.0
    alone = ArcEstimator(EstimatorConfig(), Ideal())
    out = [alone.smooth_time(float(t)) for t in stamps]
    assert np.max(np.abs(np.array(out[20:]) - stamps[20:])) > 1e-3  # no motion to go by: smoothed
    raw = ArcEstimator(EstimatorConfig(regular_stamps=False), Ideal())
    assert raw.clock is None and raw.smooth_time(1.2345, 1.0, 1.0) == 1.2345

    rng = np.random.default_rng(5)
    clock = StampClock()
    for k in range(400):
        clock.correct(3.0 + 0.025 * k + float(rng.uniform(-0.01, 0.01)))
    assert clock.regular and clock.smoothing
    assert clock.jitter == pytest.approx(0.01 / math.sqrt(3.0), rel=0.15)
    # what is left of the jitter: 2 / sqrt(the points in the fit)
    assert clock.residual_factor == pytest.approx(2.0 / math.sqrt(len(clock._points)), rel=1e-12)
    assert clock.residual_factor < 0.2


def _step(kind: str, s0: float, v0: float, u: float, dt: float) -> tuple[float, float, float, float]:
    """Where the car is after dt [s] from (s0, v0) under command u, and d(s, v)/d v0 (g, phi)."""
    if kind == "someone else drives":  # no command of ours: the speed held
        return s0 + v0 * dt, v0, dt, 1.0
    if kind == "rate limit":  # 9 m/s^2, reaching u within the interval, then holding it
        ramp = (u - v0) / 9.0
        return s0 + u * dt - (u - v0) ** 2 / 18.0, u, ramp, 0.0
    decay = math.exp(-dt / 0.2)  # a first-order loop, 0.2 s
    return s0 + u * dt + (v0 - u) * 0.2 * (1.0 - decay), u + (v0 - u) * decay, 0.2 * (1.0 - decay), decay


class _Textbook:
    """The filter written out with matrices, to hold the estimator to: F = [[1, g], [0, phi]]
    (an ideal loop, whose speed is the command, by default: g = phi = 0), q = process_noise^2 x
    activity x boost (at least `floor`), each message's noise R from its own measured speed."""

    def __init__(self, est: ArcEstimator, config: EstimatorConfig) -> None:
        self.est, self.config = est, config
        self.x = np.zeros(2)
        self.p = np.zeros((2, 2))

    def r(self, speed: float) -> np.ndarray:
        jitter = self.config.stamp_jitter
        return np.diag([self.config.position_noise**2 + (abs(speed) * jitter) ** 2, self.est.noise.speed_var(speed)])

    def predict(
        self,
        u: float,
        dt: float,
        boost: float = 1.0,
        *,
        step: tuple[float, float, float, float] | None = None,
        floor: float = 0.0,
    ) -> None:
        """dt [s] under command u; `step`: (s1, v1, g, phi) of the loop, default the ideal one's."""
        s1, v1, g, phi = step if step is not None else (self.x[0] + u * dt, u, 0.0, 0.0)
        activity = min(1.0, 0.02 + abs(v1 - self.x[1]) / dt / 4.0 + abs(v1) / 4.0)
        q = max(self.config.process_noise**2 * activity * boost, floor)
        f = np.array([[1.0, g], [0.0, phi]])
        self.p = f @ self.p @ f.T + q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
        self.x = np.array([s1, v1])

    def correct(self, s: float, v: float) -> None:
        gain = self.p @ np.linalg.inv(self.p + self.r(v))
        self.x = self.x + gain @ (np.array([s, v]) - self.x)
        self.p = (np.eye(2) - gain) @ self.p

    def spread(self, s_speed: float) -> float:
        """The innovation's standard deviation [m] for a message reading this speed."""
        return math.sqrt(self.p[0, 0] + self.r(s_speed)[0, 0])

    def check(self, *, rel: float = 1e-9, speed_abs: float = 1e-12, std_rel: float = 1e-6) -> None:
        got = self.est.estimate()
        assert got.position == pytest.approx(self.x[0], rel=rel, abs=1e-12)
        assert got.speed == pytest.approx(self.x[1], rel=rel, abs=speed_abs)
        assert got.position_std == pytest.approx(math.sqrt(self.p[0, 0]), rel=std_rel)
        assert got.speed_std == pytest.approx(math.sqrt(self.p[1, 1]), rel=std_rel)


@pytest.mark.parametrize(
    ("kind", "u"),
    [("first order", 0.6), ("first order", 3.0), ("rate limit", 0.7), ("someone else drives", 0.6)],
)
def test_the_filter_predicts_and_corrects_as_the_kalman_equations_say(kind: str, u: float) -> None:
    """Three messages, against the textbook filter: F of the loop (a first-order loop's
    exponential, a rate limit's ramp: no speed left to carry), the process noise scaled by how
    much the speed changes (capped: a steep change, 3 m/s asked of 0.5); with no command of
    ours in effect, the speed held and the process noise at least the unknown input's (the
    measurements lead). Then K = P S^-1, each message's noise from its own speed."""
    dt = 0.05
    loop = RateLimited(9.0) if kind == "rate limit" else FirstOrder(0.2, 0.2, 100.0)
    config = EstimatorConfig(regular_stamps=False)
    est = ArcEstimator(config, loop)
    history = CommandHistory(horizon=10.0)
    if kind != "someone else drives":
        history.record(0.0, u)
    book = _Textbook(est, config)
    book.x, book.p = np.array([0.1, 0.5]), book.r(0.5)
    assert est.update(0.0, 0.1, 0.5, history) == Verdict.ACCEPTED
    floor = 3.0**2 if kind == "someone else drives" else 0.0
    for k, (ds, dv) in enumerate([(0.003, -0.01), (-0.002, 0.02)], start=1):
        step = _step(kind, float(book.x[0]), float(book.x[1]), u, dt)
        book.predict(u, dt, step=step, floor=floor)
        s, v = step[0] + ds, step[1] + dv  # within the gate
        assert est.update(k * dt, s, v, history) == Verdict.ACCEPTED
        book.correct(s, v)
        assert est.estimate().time == k * dt
        # The filter linearises by a finite difference: its state agrees to 1e-7, its
        # variances to 1e-4.
        book.check(rel=1e-7, speed_abs=1e-9, std_rel=1e-4)


def _textbook(u: float) -> tuple[ArcEstimator, _Textbook, CommandHistory]:
    config = EstimatorConfig(regular_stamps=False)
    est = ArcEstimator(config, Ideal())
    history = CommandHistory(horizon=10.0)
    history.record(0.0, u)
    book = _Textbook(est, config)
    assert est.update(0.0, 0.0, u, history) == Verdict.ACCEPTED
    book.x, book.p = np.array([0.0, u]), book.r(u)
    book.check()
    return est, book, history


@pytest.mark.parametrize("sigmas", [0.5, 5.0])
def test_innovations_of_one_sign_double_the_process_noise(sigmas: float) -> None:
    """An innovation of 5 sigma (inside the 6-sigma gate) moves the running bias to 5/4: beyond
    one, the next prediction's process noise doubles; half a sigma leaves it as it is."""
    dt, u = 0.05, 1.0
    est, book, history = _textbook(u)
    book.predict(u, dt)
    offset = sigmas * book.spread(u)
    assert est.update(dt, u * dt + offset, u, history) == Verdict.ACCEPTED
    book.correct(u * dt + offset, u)
    book.check()
    book.predict(u, dt, boost=2.0 if sigmas > 4.0 else 1.0)
    assert est.update(2 * dt, 2 * u * dt, u, history) == Verdict.ACCEPTED
    book.correct(2 * u * dt, u)
    book.check()


@pytest.mark.parametrize("speed_miss", [1.8, 0.0])
def test_a_sustained_disagreement_forgets_the_prior_and_follows_the_measurements(speed_miss: float) -> None:
    """Two messages 8 cm off the model (beyond the gate, below a jump): the first is an
    outlier; the second makes it the model's error: the position's variance becomes at least
    the innovation squared, the speed's at least the speed's miss squared and the innovation's
    rate squared (1.8^2 = 3.24, or 1.6^2 = 2.56 with no speed miss), their covariance none;
    then the usual correction."""
    dt, u = 0.05, 1.0
    est, book, history = _textbook(u)
    book.predict(u, dt)
    assert est.update(dt, u * dt + 0.08, u, history) == Verdict.OUTLIER
    book.predict(u, dt)
    s, v = 2 * u * dt + 0.08, u + speed_miss
    assert est.update(2 * dt, s, v, history) == Verdict.ACCEPTED
    book.p = np.diag([max(book.p[0, 0], 0.08**2), max(book.p[1, 1], speed_miss**2, (0.08 / dt) ** 2)])
    book.correct(s, v)
    book.check()


def test_coming_to_rest_forgets_the_models_position_bias() -> None:
    """Under zero commands, at the first message that finds the car at rest, the position's
    variance is raised to (2 cm)^2 and its covariance with the speed dropped, then corrected:
    from here the estimate averages measurements."""
    dt = 0.05
    est, book, history = _textbook(0.0)
    book.predict(0.0, dt)
    assert est.update(dt, 0.001, 0.0, history) == Verdict.ACCEPTED
    book.p[0, 0], book.p[0, 1], book.p[1, 0] = max(book.p[0, 0], 0.02**2), 0.0, 0.0
    book.correct(0.001, 0.0)
    book.check()


def test_after_a_jump_the_next_message_is_judged_afresh() -> None:
    """A jump (two messages 1 m off that agree) leaves no pending outliers and no disagreement
    behind: the next message far off is a new jump's first message (not a crash on what the jump
    left), and one beyond the gate after it is one outlier again, not a disagreement already."""
    dt, u = 0.05, 1.0
    est, _, history = _textbook(u)
    assert est.update(dt, u * dt + 1.0, u, history) == Verdict.OUTLIER
    assert est.update(2 * dt, 2 * u * dt + 1.0, u, history) == Verdict.JUMP
    assert est.update(3 * dt, 3 * u * dt - 2.0, u, history) == Verdict.OUTLIER
    assert est.update(4 * dt, 4 * u * dt + 0.08, u, history) == Verdict.OUTLIER


def test_the_stamp_clock_is_a_least_squares_fit_over_its_window() -> None:
    """Stamps of a 25 ms clock with a fixed +-1, 0, +2 ms jitter pattern and one dropped
    message: each smoothed time is the least-squares line t = a + b n over the last `window`
    samples (numbered, the drop skipping a number) at this sample's number, once `warmup`
    samples are in; before that, the stamp. The jitter it reports is the running root mean
    square (weight 1/32) of the stamps' residuals from that fit; it counts as regular while
    those stay under 3/4 of the intervals' deviations from the period, which run alike."""
    period, window, warmup = 0.025, 12, 5
    clock = StampClock(window=window, warmup=warmup)
    pattern = [0.001, -0.001, 0.0, 0.002]
    numbers = [n for n in range(40) if n != 17]  # message 17 was dropped
    points: list[tuple[int, float]] = []
    residual_sq = interval_sq = 0.0
    last: tuple[int, float] | None = None
    for k, n in enumerate(numbers):
        stamp = 100.0 + n * period + pattern[k % len(pattern)]
        got = clock.correct(stamp)
        points = [*points, (n, stamp - 100.0)][-window:]
        if len(points) < warmup:
            assert got == stamp
            continue
        ns, ts = np.array(points, dtype=float).T
        b, a = np.polyfit(ns, ts, 1)
        smoothed = 100.0 + a + b * n
        if last is not None:
            deviation = (stamp - 100.0 - last[1]) / (n - last[0]) - b
            interval_sq += (deviation**2 - interval_sq) / 32.0
            residual_sq += ((stamp - smoothed) ** 2 - residual_sq) / 32.0
        last = (n, stamp - 100.0)
        regular = interval_sq > 0.0 and residual_sq <= 0.75 * interval_sq
        assert (clock._interval_sq, clock._residual_sq) == pytest.approx(
            (interval_sq, residual_sq), rel=1e-9, abs=1e-15
        )
        assert clock.regular == regular
        assert got == pytest.approx(smoothed if regular else stamp, abs=1e-12)
        if interval_sq == 0.0:
            assert clock.jitter is None  # no interval judged yet
        else:
            assert clock.jitter == pytest.approx(math.sqrt(residual_sq) if regular else 0.0, rel=1e-9)
    # A stamp 0.6 periods late is the next sample's, early: the fit goes on with it.
    late = 100.0 + 39.6 * period
    clock.correct(late)
    assert clock.jitter is not None
    # A stamp that does not move the number on (a step back): not a steady stream; afresh.
    assert clock.correct(late - 0.5 * period) == late - 0.5 * period
    assert clock.jitter is None


@pytest.mark.parametrize("jitter", [0.004, 0.0])
def test_the_position_noise_counts_the_stamp_jitter_left_after_smoothing(jitter: float) -> None:
    """Each message's position variance: the odometry's, plus (speed x the stamp error) squared,
    the stamp error being the jitter the clock measured (at least 0.2 ms: clean stamps are not
    trusted to the nanosecond) times what the smoothing leaves of it; the learner weighs its
    horizons by the same time error."""
    rng = np.random.default_rng(5)
    est = ArcEstimator(EstimatorConfig(), Ideal())
    for k in range(100):
        t = 1.0 + 0.025 * k
        est.smooth_time(t + float(rng.uniform(-jitter, jitter)), 1.5 * t, 1.5)
    clock = est.clock
    assert clock is not None and clock.jitter is not None
    assert clock.smoothing == (jitter > 0.0)  # exact stamps, evenly spaced: nothing to smooth
    assert clock.residual_factor == pytest.approx(2.0 / math.sqrt(100) if jitter else 1.0)
    expected = max(clock.jitter, 2e-4) * clock.residual_factor
    r_ss, r_vv = est._measurement_noise(1.5)
    assert r_ss == pytest.approx(est.noise.position_var + (1.5 * expected) ** 2, rel=1e-12)
    assert r_vv == est.noise.speed_var(1.5) and est.noise.time_std == pytest.approx(expected, rel=1e-12)
    assert (clock.jitter < 2e-4) == (jitter == 0.0)
