"""A login flood against a real `steerlab serve`: do health, the rig's live state and the
emergency stop still answer?

200 login attempts are kept in flight at once (wrong passwords for 200 account names, so
the per-account backoff does not shield the password checks, from 60 loopback source
addresses 127.0.0.2-61, sent by a process of its own; each attempt starts as soon as the
last one of its slot answered, after a 429 the slot waits its Retry-After or 0.1 s,
whichever is shorter), while one probe
asks `/api/health`, `/api/rig/live` and `POST /api/rig/estop` in turn with a logged-in
experimenter. Printed: p50 / p99 / max latency of each probed route with no flood (the
floor, same run) and during it, and what the logins got (401 = a password was checked,
429 = refused before checking), per second. Also printed, from /proc (CPU time, so less
swayed by the machine's load than latencies): the CPU the server's event-loop thread spends
per refused login (300 in a row from an address in backoff, before the flood), and the CPU
shares during the flood of the server, its event loop, the flood generator and the probe,
with the load average.

`--baseline REV` runs the same against the server of git revision REV (exported with
`git archive` into a temporary folder, run with this environment), so before and after come
from one run on the same machine load; `--repeat N` alternates before and after N times and
ends with the median of each figure. Every request goes to loopback only; every loop is
bounded in time.

Run: .venv/bin/python benchmarks/bench_login_flood.py [--baseline REV] [--repeat 3] [--seconds 15]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
PASSWORD = "flood-benchmark-password"
CONCURRENT = 200
SOURCES = 60
PROBES = ("GET /api/health", "GET /api/rig/live", "POST /api/rig/estop")
PROBE_TIMEOUT = 60.0
PROBE_PAUSE = 0.01
"""Pause between two probes [s]: some 10-20 samples per route and second, for a p99."""
sys.path[:0] = [str(ROOT / "tests" / "backend")]
from server_harness import free_port, start_process, stop, wait_healthy  # noqa: E402 (the tests' recipes)

COST_SOURCE = "127.0.0.250"
"""The address the refused-login cost is measured from (not one of the flood's)."""
COST_REQUESTS = 300


def cpu_seconds(pid: int, thread: int | None = None) -> float:
    """User + system CPU time [s] of process ``pid`` (or of its thread ``thread``)."""
    path = f"/proc/{pid}/task/{thread}/stat" if thread else f"/proc/{pid}/stat"
    fields = Path(path).read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def export_revision(revision: str, folder: Path) -> Path:
    """The source tree of ``revision`` (git archive) in ``folder``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", revision],
        check=True,
        capture_output=True,
    ).stdout
    target = folder / f"src-{revision[:12]}"
    target.mkdir()
    with tarfile.open(fileobj=__import__("io").BytesIO(archive)) as tar:
        tar.extractall(target, filter="data")
    return target


class Server:
    """`steerlab serve` from the source tree ``source`` on a free loopback port."""

    def __init__(self, source: Path, data_dir: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = data_dir.parent / f"server-{self.port}.log"
        env = {
            **os.environ,
            "PYTHONPATH": str(source),
            "STEERLAB_ADMIN_PASSWORD": PASSWORD,
            "STEERLAB_VIEWER__ENABLED": "false",
        }
        argv = [sys.executable, "-c", "import sys; from backend.cli import main; sys.exit(main())"]
        argv += ["serve", "--port", str(self.port), "--data-dir", str(data_dir)]
        argv += ["--listen", f"tcp/127.0.0.1:{free_port()}"]
        self.process = start_process(argv, env=env, log=self.log, cwd=source)
        wait_healthy(self.process, self.url, self.log, 120.0)

    def close(self) -> None:
        stop(self.process, timeout=20.0)


async def probe_loop(client: httpx.AsyncClient, csrf: str, until: float) -> dict[str, list]:
    """Health, live and e-stop in turn until ``until``: latencies [s] (inf = timed out)."""
    out: dict[str, list[float]] = {name: [] for name in PROBES}
    while time.monotonic() < until:
        for name in PROBES:
            method, path = name.split(" ")
            started = time.perf_counter()
            try:
                response = await client.request(
                    method, path, headers={"X-CSRF-Token": csrf}, timeout=PROBE_TIMEOUT
                )
                ok = response.status_code < 500
            except httpx.HTTPError:
                ok = False
            out[name].append(time.perf_counter() - started if ok else float("inf"))
            await asyncio.sleep(PROBE_PAUSE)
    return out


async def flood_slot(
    client: httpx.AsyncClient, source: str, username: str, until: float, outcomes: Counter
) -> None:
    attempt = 0
    while time.monotonic() < until:
        attempt += 1
        try:
            response = await client.post(
                "/api/auth/login",
                json={"username": username, "password": f"guess-{source}-{attempt}"},
                timeout=max(0.5, until - time.monotonic() + 5.0),
            )
            outcomes[response.status_code] += 1
            if response.status_code == 429:
                retry = float(response.headers.get("Retry-After", "1") or 1)
                await asyncio.sleep(min(retry, 0.1))
        except httpx.HTTPError as error:
            outcomes[f"error {type(error).__name__}"] += 1


def summary(latencies: list[float]) -> str:
    finite = sorted(latencies)
    if not finite:
        return "no samples"
    timeouts = sum(1 for x in finite if x == float("inf"))
    p50 = statistics.median(finite) * 1000
    p99 = finite[min(len(finite) - 1, round(0.99 * (len(finite) - 1)))] * 1000
    worst = finite[-1] * 1000
    text = f"p50 {p50:8.1f} ms  p99 {p99:8.1f} ms  max {worst:8.1f} ms  (n={len(finite)}"
    return text + (f", {timeouts} timed out)" if timeouts else ")")


async def flood(url: str, seconds: float) -> Counter:
    """The attackers: 200 slots over 60 source addresses for ``seconds``."""
    # one client per source address, made before the clock starts; the slots share them
    attackers = [
        httpx.AsyncClient(
            base_url=url,
            transport=httpx.AsyncHTTPTransport(
                local_address=f"127.0.0.{2 + i}",
                limits=httpx.Limits(max_connections=CONCURRENT // SOURCES + 1),
            ),
        )
        for i in range(SOURCES)
    ]
    outcomes: Counter = Counter()
    until = time.monotonic() + seconds
    await asyncio.gather(
        *(
            flood_slot(
                attackers[i % SOURCES], f"127.0.0.{2 + i % SOURCES}", f"user{i}", until, outcomes
            )
            for i in range(CONCURRENT)
        )
    )
    for attacker in attackers:
        await attacker.aclose()
    return outcomes


async def refusal_cost(url: str, pid: int) -> tuple[float, Counter]:
    """CPU [s] of the server's event-loop thread per refused login: one address fails five
    times (its free attempts), then sends :data:`COST_REQUESTS` logins in a row, nearly all
    refused in its backoff (a rare admitted one is checked on the verify pool's thread)."""
    transport = httpx.AsyncHTTPTransport(local_address=COST_SOURCE)
    async with httpx.AsyncClient(base_url=url, transport=transport) as client:
        guess = {"username": "cost-probe", "password": "wrong-cost-probe"}
        for _ in range(5):
            await client.post("/api/auth/login", json=guess, timeout=60.0)
        codes: Counter = Counter()
        started = cpu_seconds(pid, pid)
        for _ in range(COST_REQUESTS):
            codes[(await client.post("/api/auth/login", json=guess, timeout=60.0)).status_code] += 1
        spent = cpu_seconds(pid, pid) - started
    return spent / COST_REQUESTS, codes


async def measure(url: str, pid: int, seconds: float) -> dict:
    """The refused-login cost and the floor, then the probes during a flood sent by a
    process of its own (so the attackers' CPU does not delay the probe's own event loop)."""
    cost, cost_codes = await refusal_cost(url, pid)
    async with httpx.AsyncClient(base_url=url) as client:
        login = await client.post(
            "/api/auth/login", json={"username": "admin", "password": PASSWORD}, timeout=60.0
        )
        login.raise_for_status()
        csrf = login.json()["csrf_token"]
        floor = await probe_loop(client, csrf, time.monotonic() + min(5.0, seconds))
        attackers = await asyncio.create_subprocess_exec(
            sys.executable,
            __file__,
            "--flood",
            url,
            "--seconds",
            str(seconds),
            stdout=asyncio.subprocess.PIPE,
        )
        await asyncio.sleep(2.0)  # the flood is in full swing before the first probe
        clocks = (pid, (pid, pid), attackers.pid, os.getpid())
        cpu_before = [cpu_seconds(*c) if isinstance(c, tuple) else cpu_seconds(c) for c in clocks]
        wall = time.monotonic()
        during = await probe_loop(client, csrf, time.monotonic() + seconds - 3.0)
        wall = time.monotonic() - wall
        cpu_after = [cpu_seconds(*c) if isinstance(c, tuple) else cpu_seconds(c) for c in clocks]
        load = os.getloadavg()[0]
        out, _ = await attackers.communicate()
    shares = [100.0 * (b - a) / wall for a, b in zip(cpu_before, cpu_after, strict=True)]
    return {
        "cost": cost,
        "cost_codes": cost_codes,
        "floor": floor,
        "during": during,
        "outcomes": Counter(json.loads(out.decode().strip().splitlines()[-1])),
        "cpu": dict(zip(("server", "event loop", "flood", "probe"), shares, strict=True)),
        "load": load,
    }


def percentile(latencies: list[float], q: float) -> float:
    ordered = sorted(latencies)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))] * 1000


def run_one(label: str, source: Path, folder: Path, seconds: float) -> dict:
    """One server of ``source``: its figures printed and returned."""
    server = Server(source, folder / f"data-{label.split()[0]}-{time.monotonic_ns()}")
    try:
        result = asyncio.run(measure(server.url, server.process.pid, seconds))
    finally:
        server.close()
    print(f"[{label}] {source}")
    for name in PROBES:
        print(f"  {name:22s} quiet  {summary(result['floor'][name])}")
        print(f"  {'':22s} flood  {summary(result['during'][name])}")
    outcomes = result["outcomes"]
    counts = ", ".join(f"{k}: {v}" for k, v in sorted(outcomes.items(), key=str))
    print(f"  logins during the flood ({CONCURRENT} in flight, {SOURCES} addresses): {counts}")
    result["refused/s"] = outcomes.get("429", 0) / seconds
    result["checked/s"] = outcomes.get("401", 0) / seconds
    print(
        f"  per second: {result['refused/s']:.0f} refused (429), "
        f"{result['checked/s']:.1f} checked (401)"
    )
    codes = ", ".join(f"{k}: {v}" for k, v in sorted(result["cost_codes"].items()))
    print(
        f"  event-loop CPU per refused login: {result['cost'] * 1000:.2f} ms "
        f"({COST_REQUESTS} in a row from one address in backoff; {codes})"
    )
    shares = ", ".join(f"{k} {v:.0f} %" for k, v in result["cpu"].items())
    print(f"  CPU during the flood (100 % = one core): {shares}; load {result['load']:.1f}")
    return result


def print_medians(label: str, results: list[dict]) -> None:
    """The median over repeats of each route's p50 / p99 during the flood, and the rest."""

    def median(values) -> float:
        return statistics.median(values)

    print(f"[{label}] median of {len(results)} runs")
    for name in PROBES:
        p50 = median(percentile(r["during"][name], 0.5) for r in results)
        p99 = median(percentile(r["during"][name], 0.99) for r in results)
        quiet = median(percentile(r["floor"][name], 0.99) for r in results)
        print(f"  {name:22s} flood p50 {p50:8.1f} ms  p99 {p99:8.1f} ms   (quiet p99 {quiet:.1f})")
    print(
        f"  refused/s {median(r['refused/s'] for r in results):.0f}, "
        f"checked/s {median(r['checked/s'] for r in results):.1f}, "
        f"loop CPU per refusal {median(r['cost'] for r in results) * 1000:.2f} ms, "
        f"flood generator {median(r['cpu']['flood'] for r in results):.0f} % of a core, "
        f"server {median(r['cpu']['server'] for r in results):.0f} %, "
        f"load {median(r['load'] for r in results):.1f}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="git revision to measure first (before)")
    parser.add_argument("--seconds", type=float, default=15.0, help="flood duration [s]")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each, alternated")
    parser.add_argument("--flood", metavar="URL", help=argparse.SUPPRESS)  # the attackers
    args = parser.parse_args()
    if args.flood:
        outcomes = asyncio.run(flood(args.flood, args.seconds))
        print(json.dumps({str(k): v for k, v in outcomes.items()}))
        return 0
    with tempfile.TemporaryDirectory(prefix="steerlab-flood-") as tmp:
        folder = Path(tmp)
        trees = [("after (this tree)", ROOT)]
        if args.baseline:
            trees.insert(0, (f"before {args.baseline}", export_revision(args.baseline, folder)))
        results: dict[str, list[dict]] = {label: [] for label, _ in trees}
        for _ in range(max(1, args.repeat)):
            for label, source in trees:
                results[label].append(run_one(label, source, folder, args.seconds))
        if args.repeat > 1:
            for label, runs in results.items():
                print_medians(label, runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
