"""A swarm's own certificate authority for Zenoh `tls/` links between hosts.

One CA per swarm (EC P-256, 10 years), one certificate per router, issued for the router's host
names and IP addresses (subject alternative names, which Zenoh's TLS client checks on connect).
Robots and ground stations only need the CA certificate to check their router; a router presents
its own certificate to whoever connects to it (routers connecting to it log in with their user: not
mutual TLS, which would turn away robots, which have no certificate).
Generated with `cryptography` (the `secure` extra): the de-facto Python X.509 library, maintained by
the PyCA group. Private keys are written 0600.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmctl.private_files import write_private

VALID_DAYS = 3650


class TlsUnavailable(RuntimeError):
    """`cryptography` is not installed: one line saying which extra brings it."""


@dataclass(frozen=True)
class IssuedCert:
    cert: Path
    key: Path


def _crypto() -> Any:
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID
    except ImportError:
        raise TlsUnavailable(
            "TLS certificates need the 'cryptography' package: pip install 'swarmctl[secure]'"
        ) from None
    return x509, hashes, serialization, ec, NameOID


def require() -> None:
    """TlsUnavailable now, before anything is written, if `cryptography` is missing."""
    _crypto()


def _write_key(path: Path, key: object) -> None:
    _, _, serialization, _, _ = _crypto()
    pem = key.private_bytes(  # type: ignore[attr-defined]
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    write_private(path, pem.decode("ascii"))


def make_ca(directory: Path, swarm: str) -> IssuedCert:
    """ca.pem and ca.key (0600) in `directory`."""
    x509, hashes, serialization, ec, NameOID = _crypto()
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"swarmctl CA {swarm}")])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True)
        .sign(key, hashes.SHA256())
    )  # fmt: skip
    directory.mkdir(parents=True, exist_ok=True)
    out = IssuedCert(directory / "ca.pem", directory / "ca.key")
    out.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(out.key, key)
    return out


def issue(ca: IssuedCert, directory: Path, name: str, hosts: list[str]) -> IssuedCert:
    """<name>.pem and <name>.key (0600), signed by `ca`, valid for `hosts` (names or IP addresses)."""
    x509, hashes, serialization, ec, NameOID = _crypto()
    ca_cert = x509.load_pem_x509_certificate(ca.cert.read_bytes())
    ca_key = serialization.load_pem_private_key(ca.key.read_bytes(), password=None)
    key = ec.generate_private_key(ec.SECP256R1())
    sans: list[object] = []
    for h in hosts:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(h))
    now = dt.datetime.now(dt.UTC)
    from cryptography.x509.oid import ExtendedKeyUsageOID

    cert = (
        x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.SubjectAlternativeName(sans), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                       critical=False)  # fmt: skip
        .sign(ca_key, hashes.SHA256())
    )  # fmt: skip
    out = IssuedCert(directory / f"{name}.pem", directory / f"{name}.key")
    out.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(out.key, key)
    return out
