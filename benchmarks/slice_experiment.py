"""How a 1 kHz deadline loop fares beside CPU hogs, by where the hogs run and by the loop's
time slice: the normal scheduler's two knobs a user has, measured side by side.

Runs the bare deadline loop of `deadline_floor.py` (with `--work-us` of busy work per step,
as the sim node's step) in a session of its own beside `--hogs` busy processes at nice
`--hog-nice` (each bounded by the run's seconds), for every `--case` and `--slice`,
alternating, `--reps` times; prints each run's late steps, worst lateness and the loop's
mean wait on the run queue per wake-up, then the median per case and slice. Cases:

- `shared`: the hogs in the loop's session (with autogroup on, one task group: nice works
  between them);
- `own`: the hogs in a session of their own, niced with `nice` (with autogroup on, their
  group weighs as much as the loop's at the top level, whatever their nice);
- `autogroup`: as `own`, with the niceness written to the hogs' `/proc/PID/autogroup`
  (what weighs between sessions; any user may raise it for their own sessions).

`--slice MS` (repeatable; 0 = the kernel's default) gives the loop's thread an EEVDF time
slice (`set_fair_slice` below, Linux 6.12+). `--drop-sys-nice` runs everything
without CAP_SYS_NICE (`setpriv`), as a lab PC's user.

    .venv/bin/python benchmarks/slice_experiment.py --case own --case autogroup --slice 0
"""

from __future__ import annotations

import argparse
import ctypes
import errno
import json
import os
import shlex
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


_SCHED_SYSCALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}
"""(sched_setattr, sched_getattr) syscall numbers by machine."""
_SCHED_ATTR = struct.Struct("<IIQiIQQQ")
"""struct sched_attr, version 0 (48 bytes): size, policy, flags, nice, priority, runtime,
deadline, period."""


def _sched_syscall(which: int, tid: int, attr: Any) -> int:
    numbers = _SCHED_SYSCALLS.get(os.uname().machine)
    if numbers is None:
        raise OSError(errno.ENOSYS, "sched_setattr is not known on this machine")
    libc = ctypes.CDLL(None, use_errno=True)
    if which == 0:
        result = libc.syscall(numbers[0], tid, attr, 0)
    else:
        result = libc.syscall(numbers[1], tid, attr, _SCHED_ATTR.size, 0)
    if result != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code))
    return result


def set_fair_slice(slice_ms: float, tid: int = 0) -> None:
    """Ask Linux's normal scheduler (EEVDF, 6.12+) for a `slice_ms` time slice for thread
    `tid` (0: the calling one; threads it starts later inherit it), keeping its policy and
    nice level; 0 = the kernel's default. Raises ValueError for a slice outside 0.1..100 ms
    (the kernel's range) and OSError where the kernel refuses it."""
    if slice_ms != 0 and not 0.1 <= slice_ms <= 100.0:
        raise ValueError(f"a time slice must be 0 (the default) or 0.1..100 ms, got {slice_ms:g}")
    nice = os.getpriority(os.PRIO_PROCESS, tid)  # per thread on Linux: kept as it is
    fields = (_SCHED_ATTR.size, os.SCHED_OTHER, 0, nice, 0, round(slice_ms * 1e6), 0, 0)
    _sched_syscall(0, tid, ctypes.create_string_buffer(_SCHED_ATTR.pack(*fields)))


def fair_slice_ms(tid: int = 0) -> float | None:
    """Thread `tid`'s (0: the calling one) normal-scheduler time slice [ms], read back with
    sched_getattr; None under another policy or where the kernel does not say."""
    buffer = ctypes.create_string_buffer(_SCHED_ATTR.size)
    try:
        _sched_syscall(1, tid, buffer)
    except OSError:
        return None
    _, policy, _, _, _, runtime, _, _ = _SCHED_ATTR.unpack(buffer.raw)
    if policy not in (os.SCHED_OTHER, getattr(os, "SCHED_BATCH", 3)) or runtime == 0:
        return None
    return runtime / 1e6


HOG = (
    "import sys, time\n"
    "if len(sys.argv) > 1: open('/proc/self/autogroup', 'w').write(sys.argv[1])\n"
    "end = time.monotonic() + {seconds}\n"
    "while time.monotonic() < end: pass\n"
)
CASES = ("shared", "own", "autogroup")


def _unprivileged(argv: list[str], drop: bool) -> list[str]:
    if not drop:
        return argv
    return ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice", *argv]


def run_once(args: argparse.Namespace, case: str, slice_ms: float) -> dict:
    hog = [sys.executable, "-c", HOG.format(seconds=args.seconds + 2.0)]
    if case == "autogroup":
        hog = [*hog, str(args.hog_nice)]
    else:
        hog = ["nice", "-n", str(args.hog_nice), *hog]
    hog = _unprivileged(hog, args.drop_sys_nice)
    loop = [sys.executable, str(ROOT / "benchmarks" / "deadline_floor.py")]
    loop += ["--seconds", str(args.seconds), "--rate", str(args.rate)]
    loop += ["--work-us", str(args.work_us), "--slice-ms", str(slice_ms)]
    loop = _unprivileged(loop, args.drop_sys_nice)
    own = []
    if case == "shared":  # the hogs and then the loop in one new session
        started = " ".join(f'{shlex.join(hog)} & hogs="$hogs $!";' for _ in range(args.hogs))
        script = f"{started} sleep 0.3; {shlex.join(loop)}; done=$?; kill $hogs; exit $done"
        command = ["sh", "-c", script]
    else:
        own = [subprocess.Popen(hog, start_new_session=True) for _ in range(args.hogs)]
        time.sleep(0.3)
        command = loop
    try:
        done = subprocess.run(
            command,
            capture_output=True,
            text=True,
            timeout=args.seconds + 60,
            start_new_session=True,
            cwd=ROOT,
        )
        if done.returncode != 0:
            raise SystemExit(done.stderr)
        return json.loads(done.stdout.strip().splitlines()[-1])
    finally:
        for process in own:
            process.kill()
            process.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", action="append", dest="cases", choices=CASES)
    parser.add_argument(
        "--slice",
        type=float,
        action="append",
        dest="slices",
        help="[ms], repeatable; 0 = the kernel's default",
    )
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--hog-nice", type=int, default=10)
    parser.add_argument("--drop-sys-nice", action="store_true")
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument(
        "--work-us", type=float, default=50.0, help="busy work after each wake-up [µs]"
    )
    parser.add_argument("--reps", type=int, default=3)
    args = parser.parse_args()
    combos = [(c, s) for c in (args.cases or list(CASES)) for s in (args.slices or [0.0])]
    results: dict[tuple[str, float], list[dict]] = {combo: [] for combo in combos}
    for rep in range(args.reps):
        for case, slice_ms in combos if rep % 2 == 0 else list(reversed(combos)):
            load = os.getloadavg()[0]
            result = run_once(args, case, slice_ms)
            result["load"] = load
            results[case, slice_ms].append(result)
            print(
                f"rep {rep} {case:9} slice {slice_ms:g} ms: late "
                f"{100 * result['late_steps'] / result['steps']:.2f} %, max "
                f"{result['max_lateness_ms']:.1f} ms, run-queue wait "
                f"{result['run_queue_wait_us']:.0f} µs per wake-up (thread slice "
                f"{result['slice_ms']} ms, CAP_SYS_NICE {result['sys_nice']}, load {load:.1f})",
                flush=True,
            )
    print(
        f"\n{args.hogs} hogs at nice {args.hog_nice}, loop work {args.work_us:g} µs per step, "
        f"without CAP_SYS_NICE: {args.drop_sys_nice}; median [min-max] over {args.reps} runs "
        f"of {args.seconds:g} s\n"
    )
    print("| hogs | loop's slice | late steps | worst | run-queue wait per wake-up |")
    print("|---|---|---|---|---|")
    for (case, slice_ms), runs in results.items():
        late = [100 * r["late_steps"] / r["steps"] for r in runs]
        worst = [r["max_lateness_ms"] for r in runs]
        wait = [r["run_queue_wait_us"] for r in runs]
        print(
            f"| {case} | {slice_ms:g} ms | {statistics.median(late):.2f} "
            f"[{min(late):.2f}-{max(late):.2f}] % | {statistics.median(worst):.1f} ms | "
            f"{statistics.median(wait):.0f} µs |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
