"""A bare zenoh echo: the floor `bench_rig.py` measures `steerlab controller` against.

Answers every `vehicle/state` with a `GuidanceCommand` (same payload size, torque 0) that
echoes the state's `seq` and `t`, from the subscriber's callback, on a publisher with the
controller's settings. No law, no safety layer, no second thread: what is left is zenoh,
the Python callback and the machine. `--direct` answers in zenoh's own network thread
(`controller.zenoh_session.in_network_thread`, as the controller does) instead of
zenoh-python's default callback thread. Its answers name the law of the last
`trial/command` it heard ("man" before any), as the controller's do: the sim counts another
law's torque as not fresh, so the echo can answer a lab's drive in place of the
controller. With `STEERLAB_RIG_TRACE` set it
records each state's receive and answer times as the controller does
(`controller.rig_trace`).

    .venv/bin/python benchmarks/zenoh_echo.py --rig benchecho --listen tcp/127.0.0.1:17552

Behind a secured router, as the controller: `STEERLAB_ZENOH__MODE=client ... --connect
tls/HOST:7447 --role controller` (credentials from the settings' folder).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import struct
import threading
import time

import zenoh

from backend.core.config import get_settings
from controller.messages import GuidanceCommand, MessageError, TrialCommand
from controller.rig_trace import TRACE_STATE, rig_trace
from controller.zenoh_session import (
    GUIDANCE_TORQUE,
    TRIAL_COMMAND,
    VEHICLE_STATE,
    in_network_thread,
    key,
    make_config,
    real_time_publisher,
)

SEQ_AND_T = struct.Struct("<2xQd")
"""The start of every `VehicleState`: the two-byte header, then seq and t."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", required=True)
    parser.add_argument("--listen", action="append", default=[])
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--direct", action="store_true", help="answer in zenoh's network thread")
    parser.add_argument(
        "--role", help="its role on a secured network (the zenoh user name), e.g. controller"
    )
    args = parser.parse_args()
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    # The network as the settings say (STEERLAB_ZENOH__MODE=client behind a router, ...).
    given = {"listen": args.listen, "connect": args.connect}
    settings = get_settings().zenoh.model_copy(update={k: v for k, v in given.items() if v})
    with zenoh.open(make_config(settings, node=args.role)) as session:
        publisher = real_time_publisher(session, key(args.rig, GUIDANCE_TORQUE))
        trace = rig_trace("echo", state=TRACE_STATE)
        law = ["man"]

        def on_state(sample: zenoh.Sample) -> None:
            received = time.perf_counter()
            seq, t = SEQ_AND_T.unpack_from(sample.payload.to_bytes())
            publisher.put(GuidanceCommand(seq, t, 0.0, law[0]).to_bytes())
            if trace is not None:
                trace.state.add(seq, received, time.perf_counter())

        handler = in_network_thread(on_state) if args.direct else on_state
        session.declare_subscriber(key(args.rig, VEHICLE_STATE), handler)

        def on_command(sample: zenoh.Sample) -> None:
            with contextlib.suppress(MessageError):
                drive = TrialCommand.from_bytes(sample.payload).drive
                if drive is not None:
                    law[0] = drive.law

        session.declare_subscriber(key(args.rig, TRIAL_COMMAND), on_command)
        while not stop.wait(0.5):
            pass
        if trace is not None:
            trace.save()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
