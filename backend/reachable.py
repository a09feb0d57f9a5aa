"""The address a tablet on the lab network can use to reach this server.

The console is often opened on the server itself (``http://127.0.0.1:8000``), so its own
origin is no use in a tablet's pairing link or QR code. :func:`tablet_origin` gives the
server's LAN address when it serves beyond loopback, and None when the console's origin
already works (or nothing better is known). Nothing is sent anywhere: the addresses come
from this host's own name lookup.
"""

from __future__ import annotations

import ipaddress
import socket

WILDCARDS = ("0.0.0.0", "::", "")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def lan_addresses() -> list[str]:
    """This machine's non-loopback IPv4 addresses, from its own host name."""
    try:
        infos = socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)
    except OSError:
        return []
    found = []
    for info in infos:
        address = info[4][0]
        if not is_loopback(address) and address not in found:
            found.append(address)
    return found


def tablet_origin(bind_host: str, port: int, request_host: str, scheme: str) -> str | None:
    """Origin for tablet links: None to keep the console's own, else ``scheme://host:port``."""
    if is_loopback(bind_host):
        return None  # only this machine can reach the server: nothing better to offer
    if not is_loopback(request_host):
        return None  # the console itself came over the network: that address works
    if bind_host in WILDCARDS:
        addresses = lan_addresses()
        if not addresses:
            return None
        host = addresses[0]
    else:
        host = bind_host
    if ":" in host:
        host = f"[{host}]"
    return f"{scheme}://{host}:{port}"
