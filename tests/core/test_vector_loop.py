"""The array forms of the speed loops and the control law give the scalar forms' numbers."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav import FirstOrder, Ideal, MotionLimits, RateLimited, SpeedLoop
from f110nav.core.batch_law import BatchPlan
from f110nav.core.control_law import StepPlan
from f110nav.core.vector_loop import VectorLoop

LOOPS: list[SpeedLoop] = [
    Ideal(max_command=8.0),
    RateLimited(9.0, max_command=8.0),
    RateLimited(2.5),
    FirstOrder(tau_up=0.15, tau_down=0.1, saturation=6.0, max_command=8.0),
    FirstOrder(tau_up=0.05, tau_down=0.3, saturation=12.0),
]


def test_every_model_matches_its_scalar_form_on_random_inputs() -> None:
    rng = np.random.default_rng(7)
    n = 4000
    loops = [LOOPS[i % len(LOOPS)] for i in range(n)]
    vec = VectorLoop(loops)
    v = rng.uniform(-6, 6, n)
    u = rng.uniform(-9, 9, n)
    dt = rng.choice([0.0, 0.005, 0.05, 0.3, 2.0], n)
    v_end, dist = vec.propagate(v, u, dt)
    cmd = vec.command_for(v, u, np.where(dt > 0, dt, 0.05))
    excess = vec.braking_excess(np.abs(u) / 10, np.where(dt > 0, dt, 0.05))
    for i, loop in enumerate(loops):
        want_v, want_d = loop.propagate(float(v[i]), float(u[i]), float(dt[i]))
        assert abs(v_end[i] - want_v) <= 1e-12 and abs(dist[i] - want_d) <= 1e-12, (loop, v[i], u[i], dt[i])
        step = float(dt[i]) if dt[i] > 0 else 0.05
        assert abs(cmd[i] - loop.command_for(float(v[i]), float(u[i]), step)) <= 1e-9
        assert abs(excess[i] - loop.braking_excess(abs(float(u[i])) / 10, step)) <= 1e-12


def test_a_subset_keeps_each_cars_model() -> None:
    vec = VectorLoop(LOOPS)
    idx = np.array([4, 0, 3])
    v, d = vec.take(idx).propagate(np.ones(3), np.full(3, 3.0), np.full(3, 0.05))
    for j, i in enumerate(idx):
        want_v, want_d = LOOPS[i].propagate(1.0, 3.0, 0.05)
        assert abs(v[j] - want_v) <= 1e-12 and abs(d[j] - want_d) <= 1e-12


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0.5, 6.0),
    st.floats(1.0, 6.0),
    st.floats(1.0, 6.0),
    st.sampled_from([0.005, 0.025, 0.05]),
    st.lists(
        st.tuples(st.floats(-5.0, 5.0), st.floats(-6.0, 6.0), st.one_of(st.none(), st.floats(-0.3, 0.3))),
        min_size=1,
        max_size=30,
    ),
)
def test_batch_law_picks_the_scalar_laws_speed(
    vmax: float, accel: float, decel: float, period: float, cases: list[tuple[float, float, float | None]]
) -> None:
    """Also with the previous period's target (None: none) up to 0.3 m/s from the speed: at
    5 ms periods a car trailing it within the lag allowance follows its ramp in both forms."""
    limits = MotionLimits(vmax, accel, decel)
    loops = [LOOPS[i % len(LOOPS)] for i in range(len(cases))]
    n = len(cases)
    plan = BatchPlan(
        max_speed=np.full(n, vmax),
        max_accel=np.full(n, accel),
        max_decel=np.full(n, decel),
        loop=VectorLoop(loops),
        period=np.full(n, period),
    )
    remaining = np.array([c[0] for c in cases])
    speed = np.array([c[1] for c in cases])
    # (within the speed limit: a limit lowered under a drive is the scalar form's alone)
    previous = [None if c[2] is None else float(np.clip(c[1] + c[2], -vmax, vmax)) for c in cases]
    before = np.array([np.nan if p is None else p for p in previous])
    got = plan.target_speed(remaining, speed, np.full(n, 1e-4), before)
    for i, loop in enumerate(loops):
        want = StepPlan.build(limits, loop, period).target_speed(
            float(remaining[i]), float(speed[i]), snap=1e-4, previous=previous[i]
        )
        assert abs(got[i] - want) <= 1e-9, (loop, remaining[i], speed[i], previous[i])
