"""Summaries and plots of drives, for people (rich tables) and machines (JSON)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rich.markup import escape
from rich.table import Table

from f110nav.core.limits import MotionLimits
from f110nav.core.profile import optimal_profile
from f110nav.sim.closed_loop import DriveResult


def summary_table(result: DriveResult, limits: MotionLimits, *, title: str = "drive") -> Table:
    """The numbers a user checks after a drive, next to the limits they were judged by."""
    table = Table(title=title, show_header=True, header_style="bold")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_column("limit / reference", justify="right")
    ok = "[green]ok[/green]"
    table.add_row("final error (true)", f"{result.final_error_m * 1000:+.3f} mm", "goal - true travel")
    table.add_row("final error (odometry)", f"{result.odometry_error_m * 1000:+.3f} mm", "goal - odometry travel")
    table.add_row("time to rest T", f"{result.time_s:.3f} s", "")
    table.add_row("optimum T*", f"{result.optimal_time_s:.3f} s", "continuous, no latency")
    table.add_row(
        "T - T*",
        f"{result.excess_time_s:+.3f} s",
        f"dead time {result.dead_time_s:.3f} s, period {result.control_period_s:.3f} s",
    )
    table.add_row("peak true speed", f"{result.max_speed_mps:.3f} m/s", f"{limits.max_speed:g} m/s")
    table.add_row("peak true accel", f"{result.max_accel_mps2:.3f} m/s^2", f"{limits.max_accel:g} m/s^2")
    table.add_row("peak true decel", f"{result.max_decel_mps2:.3f} m/s^2", f"{limits.max_decel:g} m/s^2")
    violations = "; ".join(result.violations) if result.violations else ok
    table.add_row("limit violations", violations, "")
    table.add_row("completed", ok if result.completed else "[red]no: time limit reached[/red]", "")
    if result.reanchors:
        table.add_row("re-anchored on odometry jumps", str(result.reanchors), "see the plot")
    if result.excess_time_s < 0.0:
        table.add_row(
            "T below T*",
            "expected",
            escape(
                "limits hold per control period; within one, the car's speed loop changes speed faster "
                "than max_accel (T* ramps at max_accel throughout)"
            ),
        )
    if result.learned is not None:
        table.add_row("learned", escape(result.learned.describe()), "")
    return table


def plot_drive(result: DriveResult, limits: MotionLimits, path: Path, *, title: str = "") -> None:
    """Position and speed vs time: commanded, actual and the optimal profile (PNG/SVG/PDF)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.t
    opt_pos, opt_speed = optimal_profile(t, result.distance, limits)
    ctl = result.control
    fig, (ax_pos, ax_speed) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5), constrained_layout=True)
    ax_pos.plot(t, result.travel, label="actual (true)", color="C0", lw=2)
    ax_pos.step(ctl.t, ctl.odometry, where="post", label="odometry", color="C2", lw=1)
    ax_pos.step(ctl.t, ctl.measured, where="post", label="controller's estimate", color="C4", lw=1, alpha=0.7)
    anchors = [ctl.t[i] for i in range(1, len(ctl.jumps)) if ctl.jumps[i] > ctl.jumps[i - 1]]
    for k, when in enumerate(anchors):
        ax_pos.axvline(when, color="C3", lw=1, ls="-.", label="re-anchored (odometry jump)" if k == 0 else None)
    ax_pos.plot(t, opt_pos, "--", label="optimal profile", color="C3", lw=1)
    ax_pos.axhline(result.distance, color="0.5", lw=0.8, ls=":")
    ax_pos.set_ylabel("travel along arc [m]")
    ax_pos.legend(loc="lower right")
    ax_pos.set_title(
        title
        or f"{result.distance:g} m: error {result.final_error_m * 1000:+.3f} mm, "
        f"T = {result.time_s:.3f} s, T* = {result.optimal_time_s:.3f} s"
    )
    ax_speed.step(ctl.t, ctl.velocity, where="post", label="commanded", color="C1", lw=1)
    ax_speed.plot(t, result.speed, label="actual (true)", color="C0", lw=2)
    ax_speed.plot(t, opt_speed, "--", label="optimal profile", color="C3", lw=1)
    for bound in (limits.max_speed, -limits.max_speed):
        if np.any(np.sign(result.speed) == np.sign(bound)):
            ax_speed.axhline(bound, color="0.5", lw=0.8, ls=":")
    ax_speed.set_xlabel("time since goal [s]")
    ax_speed.set_ylabel("speed [m/s]")
    ax_speed.legend(loc="upper right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
