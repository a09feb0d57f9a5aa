"""An LSL configuration that keeps discovery and data on loopback (tests).

LSL finds streams by UDP multicast; these settings restrict it to this machine: resolve
scope "machine" with 127.0.0.1 as its only address, IPv6 off, listening on 127.0.0.1 and
127.0.0.1 as the only known peer, on ports of our own and a session id of our own so
that no other LSL program on the machine sees the streams.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

CONFIG = """[ports]
MulticastPort = {multicast}
BasePort = {base}
PortRange = 16
IPv6 = disable

[multicast]
ResolveScope = machine
MachineAddresses = {{127.0.0.1}}
ListenAddress = 127.0.0.1

[lab]
KnownPeers = {{127.0.0.1}}
SessionID = {session}
"""


def write_loopback_config(folder: Path, multicast: int, base: int) -> Path:
    """Write `lsl_api.cfg` into `folder`, point LSLAPICFG at it (before pylsl's first use)."""
    path = folder / "lsl_api.cfg"
    path.write_text(CONFIG.format(multicast=multicast, base=base, session=uuid.uuid4().hex))
    os.environ["LSLAPICFG"] = str(path)
    return path
