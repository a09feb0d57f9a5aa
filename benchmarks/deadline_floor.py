"""A bare deadline loop: the floor `bench_rig.py` sets the sim node's late steps against.

Sleeps to absolute deadlines at `--rate` (the sim node's schedule, `_Schedule`: due at
origin + k·period, a sleep to each with the timer slack at 1 µs, no work between them) for
`--seconds` and prints one JSON line: the steps, those started more than half a period
late (the sim node's `late_steps` rule; more than 50 ms behind, the schedule restarts, as
the sim's does), the worst lateness, and the mean wait on the run queue per wake-up
(/proc/thread-self/schedstat). No zenoh, no simulation: what is left is Python's sleep
and how soon this machine's scheduler runs a process that wakes every millisecond.
`--work-us` busies it after each wake-up (as the sim's step), `--slice-ms` asks for an
EEVDF time slice first (`slice_experiment.set_fair_slice`).

    .venv/bin/python benchmarks/deadline_floor.py --seconds 20
"""

from __future__ import annotations

import argparse
import array
import json
import time

from controller.health import quiet_interpreter

RESYNC_AFTER = 0.050
"""The sim node's `SimOptions.resync_after` [s]."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="[Hz]")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--work-us", type=float, default=0.0, help="busy after each wake-up")
    parser.add_argument("--slice-ms", type=float, default=0.0, help="0: the kernel's default")
    args = parser.parse_args()
    quiet_interpreter()
    if args.slice_ms:
        from slice_experiment import set_fair_slice

        set_fair_slice(args.slice_ms)
    work = args.work_us * 1e-6
    clock = time.perf_counter
    period = 1.0 / args.rate
    steps = round(args.seconds * args.rate)
    latenesses = array.array("d", bytes(8 * steps))  # preallocated: no growing in the loop
    origin, ticks = clock(), 0
    waited, wake_ups = _run_queue_wait()
    for step in range(steps):
        ticks += 1
        deadline = origin + ticks * period
        remaining = deadline - clock()
        if remaining > 0.0:
            time.sleep(remaining)
        now = clock()
        lateness = now - deadline
        latenesses[step] = lateness
        if lateness > RESYNC_AFTER:
            origin, ticks = now, 0
        while clock() - now < work:
            pass
    waited_after, wake_ups_after = _run_queue_wait()
    wait_us = (waited_after - waited) / 1e3 / max(1, wake_ups_after - wake_ups)
    late = sum(lateness > 0.5 * period for lateness in latenesses)  # after the loop: it stays bare
    worst = max(latenesses)
    late_runs, run, longest_run = 0, 0, 0
    for lateness in latenesses:
        run = run + 1 if lateness > 0.5 * period else 0
        late_runs += run == 1
        longest_run = max(longest_run, run)
    ordered = sorted(latenesses)
    quantiles = {
        f"lateness_p{q:g}_ms": 1e3 * ordered[min(steps - 1, int(q / 100 * steps))]
        for q in (50, 99, 99.9)
    }
    result = {"steps": steps, "late_steps": late, "max_lateness_ms": worst * 1e3, **quantiles}
    result |= {"late_runs": late_runs, "longest_late_run": longest_run}
    print(json.dumps({**result, "run_queue_wait_us": wait_us, **_scheduling()}))
    return 0


def _scheduling() -> dict:
    """This thread's EEVDF slice [ms] and whether the process may raise priorities."""
    found: dict = {"slice_ms": None, "sys_nice": None}
    try:
        with open("/proc/thread-self/sched") as stats:
            for line in stats:
                name, _, value = line.partition(":")
                if name.strip() == "se.slice":
                    found["slice_ms"] = int(value) / 1e6
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    found["sys_nice"] = bool(int(line.split()[1], 16) >> 23 & 1)  # CAP_SYS_NICE
    except (OSError, ValueError):
        pass
    return found


def _run_queue_wait() -> tuple[int, int]:
    """(time this thread waited on a run queue [ns], times it ran) so far."""
    try:
        with open("/proc/thread-self/schedstat") as stats:
            _, waited, runs = (int(x) for x in stats.read().split()[:3])
    except (OSError, ValueError):
        return 0, 0
    return waited, runs


if __name__ == "__main__":
    raise SystemExit(main())
