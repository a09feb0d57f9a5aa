"""`steerlab run`: the whole lab on this machine, supervised.

Starts the backend, the 3D view, the sim node and the controller node (simulated motor
and simulated driver by default) as child processes, restarts any that crash, and
publishes their state as `health/supervisor` so the console shows a restarted node.
Prints the console URL, the tablet pairing URL and the first-login password (generated
on the first start when `STEERLAB_ADMIN_PASSWORD` is unset, and kept in
`<data_dir>/initial-admin-password`, readable only by this user, until the first
administrator login removes it). Ctrl-C stops it all.
The rig's processes (sim, controller, and the lab's router, which carries their messages)
run at the supervisor's CPU priority (or `--realtime-priority`), everything else (the
server with its recorder, the 3D view) `lab.background_nice` (10) nicer, so that on a busy
PC the 1 kHz loop gets the CPU first (`--background-nice`; docs/rig.md).
`--services sim,controller` runs only the rig (the docker-compose `rig` service).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from backend.commands.serve import add_tls_arguments
from backend.commands.sim import add_realtime_argument, add_rig_arguments

SERVICES = ("backend", "viewer", "sim", "controller")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_rig_arguments(parser)
    parser.add_argument(
        "--services",
        default=",".join(SERVICES),
        help=f"comma-separated services to run (default {','.join(SERVICES)})",
    )
    parser.add_argument(
        "--motor", choices=["sim", "evdev"], default="sim", help="controller motor backend"
    )
    add_realtime_argument(parser)  # for the sim and controller nodes (docs/rig.md)
    parser.add_argument(
        "--background-nice",
        type=int,
        choices=range(20),
        metavar="N",
        help="CPU niceness added to the services that are not the rig: the server and the "
        "3D view (0..19; default: settings, lab.background_nice = 10)",
    )
    parser.add_argument("--host", help="backend bind address (default: settings, 127.0.0.1)")
    parser.add_argument("--port", type=int, help="backend port (default: settings, 8000)")
    parser.add_argument(
        "--no-demo", action="store_true", help="do not prepare the demo study on first start"
    )
    parser.add_argument(
        "--router",
        metavar="ENDPOINT",
        help="also run the lab's zenoh router on ENDPOINT (e.g. tls/127.0.0.1:7447) and "
        "connect every service to it as an authenticated client, under the access rules",
    )
    parser.add_argument(
        "--router-name",
        action="append",
        default=[],
        metavar="NAME",
        help="with --router: a DNS name or IP the rig PC dials to reach it, for the router's "
        "certificate (repeatable; `steerlab router --tls-name`)",
    )
    add_tls_arguments(parser)


def local_endpoint(endpoint: str) -> str:
    """Where this machine's services reach a router listening on `endpoint`: a wildcard
    address (`0.0.0.0`, `[::]`) becomes loopback, which the router's certificate names (a
    TLS client checks that name)."""
    protocol, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    loopback = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]", "::": "[::1]"}.get(host)
    return f"{protocol}/{loopback}:{port}" if loopback else endpoint


def parse_services(text: str) -> list[str]:
    services = [name.strip() for name in text.split(",") if name.strip()]
    unknown = sorted(set(services) - set(SERVICES))
    if unknown or not services:
        raise SystemExit(f"--services takes a list of {', '.join(SERVICES)}; got {text!r}")
    return [name for name in SERVICES if name in services]


def accounts_exist(settings) -> bool:
    """Whether the lab's database holds an account already (then no first password)."""
    from sqlalchemy import inspect, text

    from backend.db import make_engine

    engine = make_engine(settings.resolved_database_url)
    try:
        if not inspect(engine).has_table("experimenters"):
            return False
        with engine.connect() as connection:
            row = connection.execute(text("SELECT 1 FROM experimenters LIMIT 1")).first()
            return row is not None
    finally:
        engine.dispose()


def first_login_password(data_dir) -> tuple[str, bool]:
    """The admin password for the first start: (password, newly generated)."""
    import os
    import secrets

    from backend.auth import INITIAL_PASSWORD_FILE

    path = data_dir / INITIAL_PASSWORD_FILE
    if path.is_file():
        return path.read_text().strip(), False
    password = secrets.token_urlsafe(16)
    data_dir.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w") as handle:
        handle.write(password + "\n")
    return password, True


def build_services(args: argparse.Namespace, settings, password: str | None):
    import json

    from backend.supervisor import ServiceSpec, steerlab_command

    rig_options = ["--rig", settings.rig]
    for endpoint in args.connect or []:
        rig_options += ["--connect", endpoint]
    priority = getattr(args, "realtime_priority", None)
    realtime = ["--realtime-priority", str(priority)] if priority is not None else []
    host = args.host or settings.host
    port = args.port or settings.port
    background = getattr(args, "background_nice", None)
    background = settings.lab.background_nice if background is None else background
    own_session = settings.lab.background_session and background > 0
    specs = []
    if args.router:
        names = [option for name in args.router_name for option in ("--tls-name", name)]
        argv = steerlab_command("router", "--listen", args.router, *names)
        specs.append(ServiceSpec("router", argv))
    for name in parse_services(args.services):
        if name == "backend":
            env = {"STEERLAB_ADMIN_PASSWORD": password} if password else {}
            if not args.no_demo:
                env["STEERLAB_SERVER__DEMO"] = "true"
            # the backend joins the same zenoh network as the nodes (e.g. a router)
            access_log = settings.data_dir / "logs" / "access.log"  # not the terminal
            argv = steerlab_command(
                "serve",
                "--host",
                host,
                "--port",
                str(port),
                "--access-log",
                str(access_log),
                *rig_options,
            )
            if args.tls:
                argv = (*argv, "--tls" if args.tls == "on" else "--no-tls")
            specs.append(
                ServiceSpec("backend", argv, env, nice=background, own_session=own_session)
            )
        elif name == "viewer":
            if settings.viewer.enabled:
                argv = steerlab_command("view", *rig_options)
                specs.append(ServiceSpec("viewer", argv, nice=background, own_session=own_session))
        elif name == "sim":
            specs.append(ServiceSpec("sim", steerlab_command("sim", *rig_options, *realtime)))
        else:
            argv = steerlab_command("controller", "--motor", args.motor, *rig_options, *realtime)
            specs.append(ServiceSpec("controller", argv))
    if args.router:  # everyone a client of the router, authenticated (loopback too)
        network = {
            "STEERLAB_ZENOH__MODE": "client",
            "STEERLAB_ZENOH__CONNECT": json.dumps([local_endpoint(args.router)]),
            "STEERLAB_ZENOH__AUTH": "true",
        }
        specs = [
            replace(spec, env={**spec.env, **network})
            if spec.name != "router"
            else replace(spec, env={"STEERLAB_ZENOH__AUTH": "true"})
            for spec in specs
        ]
    return specs


def run(args: argparse.Namespace) -> int:
    import sys
    import threading
    import time

    from backend.commands.sim import rig_settings, zenoh_config
    from backend.core.config import tls_enabled
    from backend.core.setting_checks import run_setting_problems
    from backend.supervisor import Supervisor
    from backend.viewer.access import lab_tokens
    from controller.messages import Health
    from controller.zenoh_session import health_key

    settings = rig_settings(args)
    if args.router:
        from controller.rig_security import ensure_credentials

        ensure_credentials(settings.zenoh.credentials_dir)
        behind_router = {
            "mode": "client",
            "connect": [local_endpoint(args.router)],
            "listen": [],
            "auth": True,
        }
        settings = settings.model_copy(
            update={"zenoh": settings.zenoh.model_copy(update=behind_router)}
        )
    services = parse_services(args.services)
    problems = run_setting_problems(settings, port=args.port or settings.port, services=services)
    if problems:  # before any service starts: nothing would come up right
        for line in problems:
            print(f"steerlab: bad setting {line}", file=sys.stderr)
        return 2
    password = None
    if "backend" in services:
        from backend.auth import INITIAL_PASSWORD_FILE

        password = settings.admin_password
        generated = False
        password_file = settings.data_dir / INITIAL_PASSWORD_FILE
        if not password and (password_file.is_file() or not accounts_exist(settings)):
            password, generated = first_login_password(settings.data_dir)
        host = args.host or settings.host
        port = args.port or settings.port
        served = settings.model_copy(update={"host": host})
        if args.tls:
            served = served.model_copy(
                update={"server": served.server.model_copy(update={"tls": args.tls})}
            )
        scheme = "https" if tls_enabled(served) else "http"
        base = f"{scheme}://{host}:{port}"
        print("steerlab lab")
        print(f"  console          {base}/")
        print(f"  tablet pairing   {base}/tablet")
        print(
            f"  3D view          http://{settings.viewer.host}:{settings.viewer.port}/"
            f"?token={lab_tokens(settings).experimenter_view}   (linked on the session pages)"
        )
        if settings.viewer.enabled and settings.viewer.display_port is not None:
            print(
                f"  driver's screens http://{settings.viewer.host}:"
                f"{settings.viewer.display_port}/display?screen=… (links on /console/rig)"
            )
        if settings.admin_password:
            print(f"  first login      admin / {password}   (from STEERLAB_ADMIN_PASSWORD)")
        elif password:
            source = "generated now" if generated else f"kept in {password_file}"
            print(f"  first login      admin / {password}   ({source}; removed at first login)")
        else:
            print("  accounts         exist already (steerlab user list)")
        print("  stop             Ctrl-C")

    import zenoh

    started = time.monotonic()
    config = zenoh_config(settings.zenoh, "supervisor")
    publishers: list = []
    lock = threading.Lock()

    def publish(snapshot: dict) -> None:
        values: dict = {}
        for name, status in snapshot["services"].items():
            values[f"{name}_running"] = status["running"]
            values[f"{name}_restarts"] = status["restarts"]
            values[f"{name}_last_exit_code"] = status["last_exit_code"]
            values[f"{name}_gave_up"] = status["gave_up"]
        if snapshot["events"]:
            last = snapshot["events"][-1]
            values["last_event"] = f"{last['service']} {last['event']}"
        message = Health("supervisor", time.monotonic() - started, values)
        with lock:
            for publisher in publishers:
                publisher.put(message.to_bytes())

    supervisor = Supervisor(build_services(args, settings, password), on_change=publish)
    stop_heartbeat = threading.Event()

    def heartbeat() -> None:
        session = None
        while session is None:  # behind a router: once the supervised router is up
            try:
                session = zenoh.open(config)
            except zenoh.ZError:
                if stop_heartbeat.wait(0.5):
                    return
        with session:
            publisher = session.declare_publisher(health_key(settings.rig, "supervisor"))
            with lock:
                publishers.append(publisher)
            while not stop_heartbeat.wait(1.0):
                publish(supervisor.snapshot())
            with lock:
                publishers.clear()

    thread = threading.Thread(target=heartbeat, name="supervisor-health", daemon=True)
    thread.start()
    try:
        supervisor.run()
    finally:
        stop_heartbeat.set()
        thread.join(2.0)
    return 0
