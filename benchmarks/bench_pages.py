"""How fast the browser pages answer: page renders, static files, the QR code, and the live
readout the session page polls, through a real uvicorn server on loopback (no rig link).

Run: ``.venv/bin/python benchmarks/bench_pages.py [--requests N]``. Prints the median and
99th percentile latency of each request [ms] and the requests per second one client gets.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import tempfile
import threading
import time

import httpx


def main(requests: int) -> None:
    import uvicorn

    from backend.core.config import ServerSettings, Settings, ViewerSettings
    from backend.main import create_app

    password = "bench-pages-password"
    settings = Settings(
        data_dir=tempfile.mkdtemp(prefix="bench_pages_"),
        admin_password=password,
        server=ServerSettings(rig_link=False),
        viewer=ViewerSettings(enabled=False),
    )
    listener = socket.socket()
    listener.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # as uvicorn's own sockets
    listener.bind(("127.0.0.1", 0))
    url = f"http://127.0.0.1:{listener.getsockname()[1]}"
    server = uvicorn.Server(uvicorn.Config(create_app(settings), log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [listener]}, daemon=True)
    thread.start()
    with httpx.Client(base_url=url, timeout=30.0) as client:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if client.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.1)
        csrf = client.post(
            "/api/auth/login", json={"username": "admin", "password": password}
        ).json()["csrf_token"]
        headers = {"X-CSRF-Token": csrf}
        study = client.post("/api/studies", json={"name": "bench"}, headers=headers).json()
        participant = client.post(
            f"/api/studies/{study['id']}/participants", json={"code": "B01"}, headers=headers
        ).json()
        session = participant["session_id"]
        targets = {
            "login page (redirect)": ("/login", None),
            "studies page": ("/console", None),
            "session page": (f"/console/sessions/{session}", None),
            "statistics page": (f"/console/studies/{study['id']}/statistics", None),
            "tablet page": ("/tablet", None),
            "static session.js": ("/static/js/session.js", None),
            "session JSON (page poll)": (f"/api/sessions/{session}", None),
            "rig live JSON (page poll)": ("/api/rig/live", None),
            "tablet status (page poll)": (f"/console/sessions/{session}/tablet", None),
        }
        print(f"{'request':32s} {'p50 [ms]':>9s} {'p99 [ms]':>9s} {'req/s':>8s}")
        for name, (path, _) in targets.items():
            client.get(path)  # warm up
            times = []
            for _ in range(requests):
                start = time.perf_counter()
                response = client.get(path, follow_redirects=False)
                times.append((time.perf_counter() - start) * 1e3)
                if response.status_code >= 400:
                    raise RuntimeError(f"{path}: HTTP {response.status_code}")
            times.sort()
            p99 = times[min(len(times) - 1, int(0.99 * len(times)))]
            print(
                f"{name:32s} {statistics.median(times):9.2f} {p99:9.2f} "
                f"{1e3 / statistics.mean(times):8.0f}"
            )
    server.should_exit = True
    thread.join(timeout=10)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=200, help="requests per target")
    main(parser.parse_args().requests)
