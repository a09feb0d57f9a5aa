"""HTTPS for the lab network: a lab certificate authority and a server certificate it signs.

When the experiment server is reachable beyond loopback (or ``--tls`` is asked for) and no
certificate is configured (``server.tls_cert`` / ``server.tls_key``), the first start makes
``<data_dir>/tls/``:

- ``lab-ca.pem`` — the lab's own certificate authority (10 years). Its SHA-256
  fingerprint is printed at every start; install it on each tablet once (see
  :func:`trust_instructions`), then the tablet trusts the server without warnings.
- ``lab-ca-key.pem`` — its private key (0600; never leaves this machine).
- ``server.pem`` / ``server-key.pem`` — the server certificate (2 years) for this machine's
  names and addresses (the host name, the bind address, ``server.tls_hosts``, loopback).
  It is made again when the names change or it nears its end; the CA stays, so tablets
  need not be touched again.

Keys are EC P-256 (``cryptography``); nothing is downloaded.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import socket
from dataclasses import dataclass
from pathlib import Path

__all__ = ["LabCertificate", "ensure_lab_certificate", "fingerprint", "trust_instructions"]

TLS_DIR = "tls"
CA_FILE = "lab-ca.pem"
CA_KEY_FILE = "lab-ca-key.pem"
CERT_FILE = "server.pem"
KEY_FILE = "server-key.pem"
CA_DAYS = 3650
SERVER_DAYS = 730
RENEW_BEFORE_DAYS = 30


@dataclass(frozen=True)
class LabCertificate:
    """Where the server's certificate and key are, and the lab CA to trust."""

    cert: Path
    key: Path
    ca: Path
    ca_fingerprint: str
    """SHA-256 of the CA certificate, ``AB:CD:…`` (what a tablet shows before trusting it)."""
    created: bool
    """Made (or renewed) by this call."""


def fingerprint(pem: bytes) -> str:
    """SHA-256 fingerprint of a PEM certificate as colon-separated hex."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes

    digest = x509.load_pem_x509_certificate(pem).fingerprint(hashes.SHA256())
    return ":".join(f"{b:02X}" for b in digest)


def machine_names(bind_host: str, extra: list[str]) -> list[str]:
    """Names and addresses the server certificate covers (no network traffic is sent)."""
    names = {"localhost", "127.0.0.1", "::1", *extra}
    if bind_host not in ("0.0.0.0", "::", ""):
        names.add(bind_host)
    hostname = socket.gethostname()
    names.add(hostname)
    try:
        for info in socket.getaddrinfo(hostname, None):
            names.add(info[4][0].split("%")[0])
    except OSError:
        pass  # no resolver entry for the host name: the configured names still count
    return sorted(names)


def _write_private(path: Path, data: bytes) -> None:
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "wb") as handle:
        handle.write(data)


def _subject_names(names: list[str]):
    from cryptography import x509

    entries = []
    for name in names:
        try:
            entries.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            entries.append(x509.DNSName(name))
    return entries


def _covers(cert, names: list[str]) -> bool:
    from cryptography import x509

    try:
        present = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return False
    have = {str(v) for v in present.get_values_for_type(x509.DNSName)}
    have |= {str(v) for v in present.get_values_for_type(x509.IPAddress)}
    return set(names) <= have


def ensure_lab_certificate(
    data_dir: Path, bind_host: str, extra_names: list[str]
) -> LabCertificate:
    """The lab CA and a server certificate for this machine, made when missing or stale."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    folder = data_dir / TLS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o700)
    ca_path, ca_key_path = folder / CA_FILE, folder / CA_KEY_FILE
    cert_path, key_path = folder / CERT_FILE, folder / KEY_FILE
    now = dt.datetime.now(dt.UTC)
    created = False

    def pem_key(key) -> bytes:
        return key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )

    if ca_path.is_file() and ca_key_path.is_file():
        ca_cert = x509.load_pem_x509_certificate(ca_path.read_bytes())
        ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), password=None)
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_name = x509.Name(
            [
                x509.NameAttribute(NameOID.ORGANIZATION_NAME, "steerlab lab"),
                x509.NameAttribute(
                    NameOID.COMMON_NAME, f"steerlab lab CA {socket.gethostname()[:40]}"
                ),
            ]
        )
        ca_cert = (
            x509.CertificateBuilder()
            .subject_name(ca_name)
            .issuer_name(ca_name)
            .public_key(ca_key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=CA_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    key_cert_sign=True,
                    crl_sign=True,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(
                x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False
            )
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(ca_key_path, pem_key(ca_key))
        ca_path.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
        ca_path.chmod(0o644)  # public: it is handed to tablets
        created = True

    names = machine_names(bind_host, extra_names)
    fresh = False
    if not created and cert_path.is_file() and key_path.is_file():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        fresh = (
            cert.issuer == ca_cert.subject
            and cert.not_valid_after_utc - now > dt.timedelta(days=RENEW_BEFORE_DAYS)
            and _covers(cert, names)
        )
    if not fresh:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(
                x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, socket.gethostname()[:60])])
            )
            .issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=SERVER_DAYS))
            .add_extension(x509.SubjectAlternativeName(_subject_names(names)), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                critical=False,
            )
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(key_path, pem_key(key))
        cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        created = True
    return LabCertificate(cert_path, key_path, ca_path, fingerprint(ca_path.read_bytes()), created)


def trust_instructions(lab: LabCertificate, base_url: str) -> str:
    """What to tell the experimenter at start: the fingerprint and how a tablet trusts it."""
    return "\n".join(
        [
            "steerlab: HTTPS with the lab's own certificate authority",
            f"  CA certificate   {lab.ca}  (also at {base_url}/tls/lab-ca.pem)",
            f"  SHA-256          {lab.ca_fingerprint}",
            "  Trust it once on each tablet (compare the fingerprint):",
            "    Android: download the file, Settings > Security > Encryption & credentials >",
            "             Install a certificate > CA certificate.",
            "    iPad:    open the file in Safari, Settings > General > VPN & Device Management",
            "             > install the profile, then Settings > General > About >",
            "             Certificate Trust Settings > switch on full trust for it.",
            "  Until then the browser warns; do not type passwords past a warning whose",
            "  fingerprint differs.",
        ]
    )
