"""``swarm certs``: a private CA and one leaf certificate per identity (cryptography).

The identities, their file names and what the certificates must hold are in
:mod:`swarm_runtime.net.security`; this module only makes the files.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import logging
import secrets
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm_runtime.errors import SecurityError
from swarm_runtime.net.security import (
    CA_DAYS,
    CA_NAME,
    CLOCK_SKEW,
    DEFAULT_EXTRA,
    DEFAULT_HOSTS,
    LEAF_DAYS,
    cert_paths,
    identities,
)

log = logging.getLogger(__name__)


def _san(hosts: tuple[str, ...]) -> x509.SubjectAlternativeName:
    if not hosts:
        raise SecurityError("no --host given: a certificate needs at least one host name or IP")
    entries: list[x509.GeneralName] = []
    for host in hosts:
        try:
            entries.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            if not host or "/" in host or " " in host:
                raise SecurityError(
                    f"host {host!r} is neither an IP address nor a DNS name"
                ) from None
            entries.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(entries)


def _builder(
    subject: str, issuer: x509.Name, key: ec.EllipticCurvePrivateKey, days: int
) -> x509.CertificateBuilder:
    now = dt.datetime.now(dt.UTC)
    return (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
        .issuer_name(issuer)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - CLOCK_SKEW)
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
    )


def _make_ca() -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = ec.generate_private_key(ec.SECP256R1())
    # a unique CA name: a leaf from another swarm's CA then fails as UnknownIssuer
    # (in the listener's log), not as a confusing BadSignature against a same-named CA
    cn = f"swarm CA {secrets.token_hex(4)}"
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])
    usage = x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=True,
        crl_sign=True,
        encipher_only=False,
        decipher_only=False,
    )
    cert = (
        _builder(cn, name, key, CA_DAYS)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(usage, critical=True)
        .sign(key, hashes.SHA256())
    )
    return cert, key


def _make_leaf(
    name: str,
    ca: x509.Certificate,
    ca_key: ec.EllipticCurvePrivateKey,
    san: x509.SubjectAlternativeName,
) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = ec.generate_private_key(ec.SECP256R1())
    usage = x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=True,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=False,
        crl_sign=False,
        encipher_only=False,
        decipher_only=False,
    )
    eku = x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH])
    aki = x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key())
    cert = (
        _builder(name, ca.subject, key, LEAF_DAYS)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(usage, critical=True)
        .add_extension(eku, critical=False)
        .add_extension(san, critical=False)
        .add_extension(aki, critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    return cert, key


def _write(
    cert: x509.Certificate, key: ec.EllipticCurvePrivateKey, paths: tuple[Path, Path]
) -> None:
    cert_path, key_path = paths
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    pkcs8 = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    key_path.touch(mode=0o600, exist_ok=True)
    key_path.chmod(0o600)  # private keys readable by their owner only
    key_path.write_bytes(pkcs8)


def make_certs(
    out_dir: Path,
    drones: int,
    extra: tuple[str, ...] = DEFAULT_EXTRA,
    hosts: tuple[str, ...] = DEFAULT_HOSTS,
    force: bool = False,
) -> dict[str, tuple[Path, Path]]:
    """Write a CA and one leaf certificate per identity into ``out_dir``.

    Files: ``ca.pem`` / ``ca-key.pem`` and ``<name>.pem`` / ``<name>-key.pem`` (PKCS#8,
    EC P-256, mode 0600) for ``drone-0`` .. ``drone-{drones-1}`` and every name in
    ``extra``. Every leaf carries the same SAN (``hosts``: DNS names and IPs), so any of
    them can serve as a listener on those hosts.
    Returns ``{name: (cert_path, key_path)}``, the CA included under ``"ca"``.
    Raises SecurityError when ``out_dir`` is a non-empty directory and not ``force``.
    """
    names = identities(drones, extra)
    san = _san(hosts)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise SecurityError(f"{out_dir} exists and is not a directory; choose another --out")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise SecurityError(
            f"{out_dir} is not empty; choose another --out or pass --force to overwrite "
            "(every process then needs the new certificates)"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    ca, ca_key = _make_ca()
    written = {CA_NAME: cert_paths(out_dir, CA_NAME)}
    _write(ca, ca_key, written[CA_NAME])
    for name in names:
        cert, key = _make_leaf(name, ca, ca_key, san)
        written[name] = cert_paths(out_dir, name)
        _write(cert, key, written[name])
    log.info("wrote a CA and %d certificates to %s", len(names), out_dir)
    return written
