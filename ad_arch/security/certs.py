"""A development certificate authority and the certificates it signs, for zenoh's TLS links.

Every certificate is X.509 v3 with an ECDSA P-256 key, as rustls (zenoh's TLS) requires:
subject alternative names (rustls ignores the common name when checking a host name), key
usages, and extended key usages (``serverAuth`` for the router's listening side,
``clientAuth`` for every process that connects with mTLS). The common name of each
certificate is its role, which zenoh's access control matches as ``cert_common_names``.

Private keys are written unencrypted (zenoh reads them without a passphrase), readable by the
owner only.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError
from ..extras import require

if TYPE_CHECKING:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
else:  # cryptography is the secure extra: without it, `ad certs` names the extra to install
    _WHAT = "`ad certs` (the secure profile's certificates)"
    x509 = require("cryptography.x509", _WHAT)
    hashes = require("cryptography.hazmat.primitives.hashes", _WHAT)
    serialization = require("cryptography.hazmat.primitives.serialization", _WHAT)
    ec = require("cryptography.hazmat.primitives.asymmetric.ec", _WHAT)
    ExtendedKeyUsageOID = require("cryptography.x509.oid", _WHAT).ExtendedKeyUsageOID
    NameOID = require("cryptography.x509.oid", _WHAT).NameOID

_ORGANISATION = "ad_arch development"


@dataclass(frozen=True)
class IssuedCertificate:
    """A certificate and its private key, in memory and (once written) on disk."""

    common_name: str
    certificate: x509.Certificate
    private_key: ec.EllipticCurvePrivateKey

    def certificate_pem(self) -> bytes:
        return self.certificate.public_bytes(serialization.Encoding.PEM)

    def private_key_pem(self) -> bytes:
        return self.private_key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())

    def write(self, certificate_path: Path, key_path: Path) -> None:
        certificate_path.parent.mkdir(parents=True, exist_ok=True)
        certificate_path.write_bytes(self.certificate_pem())
        write_secret(key_path, self.private_key_pem())


def write_secret(path: Path, content: bytes) -> None:
    """Write ``content`` readable by the owner only, from the first byte on."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        path.unlink()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as handle:
        handle.write(content)


def _name(common_name: str) -> x509.Name:
    return x509.Name([
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, _ORGANISATION),
        x509.NameAttribute(NameOID.COMMON_NAME, common_name),
    ])


def _validity(days: int) -> tuple[datetime.datetime, datetime.datetime]:
    if days < 1:
        raise ConfigError(f"certificate validity of {days} days is too short; use at least 1 day")
    # Backdated a little so a peer whose clock runs slightly behind still accepts it.
    now = datetime.datetime.now(datetime.UTC)
    return now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)


def make_certificate_authority(common_name: str = "ad_arch development CA", *, days: int = 3650) -> IssuedCertificate:
    key = ec.generate_private_key(ec.SECP256R1())
    not_before, not_after = _validity(days)
    public = key.public_key()
    certificate = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(_name(common_name))
        .public_key(public)
        .serial_number(x509.random_serial_number())
        .not_valid_before(not_before)
        .not_valid_after(not_after)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                     content_commitment=False, key_encipherment=False, data_encipherment=False,
                                     key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(public), critical=False)
        .sign(key, hashes.SHA256())
    )
    return IssuedCertificate(common_name, certificate, key)


def _subject_alternative_names(hosts: Sequence[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def issue_certificate(authority: IssuedCertificate, common_name: str, *, hosts: Sequence[str] = (),
                      server: bool = False, client: bool = True, days: int = 365) -> IssuedCertificate:
    """A leaf certificate for ``common_name`` signed by ``authority``.

    ``hosts`` are the DNS names and IP addresses a connecting side may use to reach it (only
    a listening side needs them, but a name is always included so the SAN is never empty).
    """
    if not (server or client):
        raise ConfigError(f"certificate {common_name!r} must be usable as a server, a client, or both")
    key = ec.generate_private_key(ec.SECP256R1())
    not_before, not_after = _validity(days)
    usages = ([ExtendedKeyUsageOID.SERVER_AUTH] if server else []) + (
        [ExtendedKeyUsageOID.CLIENT_AUTH] if client else [])
    alternative_names = _subject_alternative_names(list(dict.fromkeys([common_name, *hosts])))
    authority_key = authority.certificate.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    certificate = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(authority.certificate.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(not_before)
        .not_valid_after(not_after)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                     content_commitment=False, key_encipherment=False, data_encipherment=False,
                                     key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.SubjectAlternativeName(alternative_names), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(authority_key), critical=False)
        .sign(authority.private_key, hashes.SHA256())
    )
    return IssuedCertificate(common_name, certificate, key)


def load_certificate_authority(certificate_path: Path, key_path: Path) -> IssuedCertificate:
    """An existing CA, to issue more certificates with it (``ad certs`` keeps a CA it finds)."""
    try:
        certificate = x509.load_pem_x509_certificate(certificate_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    except (OSError, ValueError) as exc:
        raise ConfigError(
            f"cannot load the CA from {certificate_path} and {key_path}: {exc}; delete both to make a new "
            "CA (every certificate must then be issued again)") from exc
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ConfigError(f"CA key {key_path} is not an EC key; delete the CA files to make a new one")
    common_name = certificate.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
    return IssuedCertificate(str(common_name), certificate, key)
