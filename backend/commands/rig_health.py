"""`steerlab rig-health`: exit 0 when the rig's nodes report health, 1 otherwise.

Listens on `steerlab/{rig}/health/*` until every required node (default: sim and
controller) has published a health message, or the timeout passes. Used as the docker
health check of the rig service and handy on a lab PC to see that a rig is up.

It also warns (without failing) when a rig node runs on the normal scheduler and shows a
timing tail, in its last health window or since it started: states left unanswered, more
than `LATE_STEPS_LIMIT` late steps, or (last window) a state → torque round trip p99
above `ROUND_TRIP_P99_LIMIT_MS`. CPython
on a busy PC cannot promise the 1 kHz loop more (`docs/rig.md`, "Timing and safety");
the cure is a core of its own or `--realtime-priority`; without those rights, the console's
3D view paused during drives and, with autogroup on, the heavy work beside the rig (the
browser) in a session of its own at a lower autogroup niceness.
"""

from __future__ import annotations

import argparse

from backend.commands.sim import add_rig_arguments

LATE_STEPS_LIMIT = 0.005
"""Fraction of late sim steps in a health window above which the rig shows a tail."""
ROUND_TRIP_P99_LIMIT_MS = 5.0
"""State → torque round-trip p99 [ms] above which the rig shows a tail."""


def _sim_tail(sim: dict, steps: str, late: str, unanswered: str, span: str) -> list[str]:
    """The sim's tail over one span of its health: its `unanswered` states and, above
    `LATE_STEPS_LIMIT`, its `late` of `steps` steps (names of its health values)."""
    tails = []
    n_steps, n_late = sim.get(steps) or 0, sim.get(late) or 0
    if sim.get(unanswered):
        tails.append(f"{sim[unanswered]} states unanswered {span}")
    if n_steps and n_late / n_steps > LATE_STEPS_LIMIT:
        tails.append(f"{n_late} of {n_steps} sim steps late {span}")
    return tails


def timing_warnings(seen: dict[str, dict]) -> list[str]:
    """Warnings for the rig nodes that run on the normal scheduler and show a tail: in the
    sim's last health window, or since it started (a tail of a drive that has ended)."""
    tails = []
    sim = seen.get("sim")
    if sim is not None:
        window = ("steps_window", "late_steps_window", "unanswered_window")
        tails += _sim_tail(sim, *window, "in the last second")
        p99 = sim.get("round_trip_p99_ms")
        if isinstance(p99, (int, float)) and p99 > ROUND_TRIP_P99_LIMIT_MS:
            tails.append(f"state -> torque p99 {p99:.1f} ms")
        tails += _sim_tail(sim, "steps", "late_steps", "unanswered_states", "since it started")
    normal = [
        node
        for node in ("sim", "controller")
        if node in seen and not seen[node].get("realtime_priority")
    ]
    if not tails or not normal:
        return []
    without_rights = (
        " Without those rights: pause the 3D view in the console's session page during "
        "drives (its Pause button: drawn in software it takes most of a core)"
    )
    if autogroup_enabled():
        without_rights += (
            ", and start the browser (and any other heavy work) in a session of its own at a "
            "lower autogroup niceness: steerlab background -- firefox URL"
        )
    without_rights += ' (docs/rig.md, "What a lab PC should do").'
    return [
        f"warning: {' and '.join(normal)} on the normal scheduler, and the rig shows a tail "
        f"({'; '.join(tails)}). Give the rig a core of its own (isolcpus / taskset) or run "
        "the nodes with --realtime-priority N (needs CAP_SYS_NICE or an rtprio limit)."
        + without_rights
    ]


def autogroup_enabled() -> bool:
    """Whether Linux's normal scheduler shares the CPU between sessions first (autogroup),
    so that a thread's niceness only counts inside its own session."""
    try:
        with open("/proc/sys/kernel/sched_autogroup_enabled") as flag:
            return flag.read().strip() == "1"
    except OSError:
        return False


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_rig_arguments(parser)
    parser.add_argument(
        "--nodes", default="sim,controller", help="nodes that must report (default sim,controller)"
    )
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait (default 3)")


def run(args: argparse.Namespace) -> int:
    import threading
    import time

    import zenoh

    from backend.commands.sim import rig_settings, zenoh_config
    from controller.messages import Health, MessageError
    from controller.zenoh_session import health_key

    settings = rig_settings(args)
    required = {name.strip() for name in args.nodes.split(",") if name.strip()}
    seen: dict[str, dict] = {}
    all_seen = threading.Event()

    def on_health(sample) -> None:
        try:
            health = Health.from_bytes(sample.payload.to_bytes())
        except MessageError:
            return
        seen[health.node] = health.values
        if required <= set(seen):
            all_seen.set()

    with zenoh.open(zenoh_config(settings.zenoh, "supervisor")) as session:
        session.declare_subscriber(health_key(settings.rig, "*"), on_health)
        all_seen.wait(args.timeout)
        time.sleep(0)  # let a callback in flight finish before we read `seen`
    missing = sorted(required - set(seen))
    for node in sorted(seen):
        print(f"{node}: ok {seen[node]}")
    for warning in timing_warnings(seen):
        print(warning)
    if missing:
        print(f"no health from: {', '.join(missing)} (rig {settings.rig!r})")
        return 1
    return 0
