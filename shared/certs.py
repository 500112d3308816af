"""Self-signed OPC UA application instance certificates and CA-less trust lists.

Each application (the PLC server, the gateway, ...) gets an RSA-2048 key and a self-signed
X.509 v3 certificate (SHA-256) as OPC 10000-6 6.2.2 asks of a self-signed application
instance certificate: the application URI ``urn:deltaplan:<name>`` in subjectAltName (with the
DNS names and IP addresses the application is reached at), keyUsage digitalSignature,
nonRepudiation, keyEncipherment, dataEncipherment and keyCertSign, extendedKeyUsage serverAuth
and clientAuth, basicConstraints cA=TRUE pathLen=0 (the certificate signs itself).

A trust list is an explicit set of certificates: a peer is trusted when the very certificate it
presents (byte for byte, DER) is in the list.  No CA is involved, so revoking trust is deleting
a file.

Files written by :func:`write_cert_set` for each name::

    <dir>/<name>.der   certificate, DER (what OPC UA puts on the wire)
    <dir>/<name>.pem   the same certificate, PEM (for people and other tools)
    <dir>/<name>.key   private key, PEM PKCS#8, unencrypted, mode 0600
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import ipaddress
import os
import socket
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec, rsa
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from shared.errors import InputError

URI_PREFIX = "urn:deltaplan:"
DEFAULT_NAMES = ("server", "gateway")
KEY_BITS = 2048


def application_uri(name: str) -> str:
    """The application URI of a deltaplan application called ``name``."""
    return f"{URI_PREFIX}{name}"


def default_hosts() -> tuple[str, ...]:
    """DNS names / addresses put into subjectAltName by default: localhost, 127.0.0.1 and this
    machine's host name."""
    hosts = ["localhost", "127.0.0.1"]
    name = socket.gethostname()
    if name and name not in hosts:
        hosts.append(name)
    return tuple(hosts)


@dataclass(frozen=True)
class CertFiles:
    """Paths of one application's certificate (DER and PEM) and private key."""

    name: str
    uri: str
    cert_der: Path
    cert_pem: Path
    key: Path


def make_self_signed(name: str, *, uri: str | None = None, hosts: Sequence[str] | None = None,
                     days: int = 365) -> tuple[x509.Certificate, rsa.RSAPrivateKey]:
    """A new RSA-2048 key and a self-signed application certificate for ``name``, valid from
    now (minus 5 minutes of clock tolerance) for ``days`` days."""
    if not name or any(c in name for c in "/\\,") or name.startswith("."):
        raise InputError(f"certificate name {name!r} must be a plain file name")
    uri = uri or application_uri(name)
    hosts = tuple(hosts) if hosts is not None else default_hosts()
    key = rsa.generate_private_key(public_exponent=65537, key_size=KEY_BITS)
    subject = x509.Name([
        x509.NameAttribute(NameOID.COMMON_NAME, f"deltaplan {name}"),
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "deltaplan"),
    ])
    san: list[x509.GeneralName] = [x509.UniformResourceIdentifier(uri)]
    for host in hosts:
        try:
            san.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            san.append(x509.DNSName(host))
    now = _dt.datetime.now(_dt.UTC)
    public = key.public_key()
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(public)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - _dt.timedelta(minutes=5))
        .not_valid_after(now + _dt.timedelta(days=days))
        .add_extension(x509.SubjectAlternativeName(san), critical=False)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(
            digital_signature=True, content_commitment=True, key_encipherment=True,
            data_encipherment=True, key_agreement=False, key_cert_sign=True, crl_sign=False,
            encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                              ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(public), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(public), critical=False)
        .sign(key, hashes.SHA256())
    )
    return cert, key


def write_cert_set(out_dir: str | Path, names: Iterable[str] = DEFAULT_NAMES, *,
                   hosts: Sequence[str] | None = None, days: int = 365,
                   overwrite: bool = False) -> list[CertFiles]:
    """Write a certificate and key for each of ``names`` into ``out_dir`` (created, mode 0700);
    refuses to replace existing files unless ``overwrite``.  Returns what was written."""
    out = Path(out_dir)
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise InputError("no certificate names given")
    if len(set(names)) != len(names):
        raise InputError(f"certificate names repeat: {', '.join(names)}")
    written: list[CertFiles] = []
    plan = [CertFiles(n, application_uri(n), out / f"{n}.der", out / f"{n}.pem", out / f"{n}.key")
            for n in names]
    if not overwrite:
        for files in plan:
            for path in (files.cert_der, files.cert_pem, files.key):
                if path.exists():
                    raise InputError("exists; pass --force to replace it", path=str(path))
    _private_dir(out)
    for files in plan:
        cert, key = make_self_signed(files.name, uri=files.uri, hosts=hosts, days=days)
        _write_key(files.key, key)
        files.cert_der.write_bytes(cert.public_bytes(serialization.Encoding.DER))
        files.cert_pem.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        written.append(files)
    return written


def load_certificate(path: str | Path) -> x509.Certificate:
    """Read a certificate file, DER or PEM."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read certificate: {exc.strerror}", path=str(p)) from None
    try:
        if data.lstrip().startswith(b"-----BEGIN"):
            return x509.load_pem_x509_certificate(data)
        return x509.load_der_x509_certificate(data)
    except ValueError as exc:
        raise InputError(f"not a certificate: {exc}", path=str(p)) from None


def file_format(path: str | Path) -> str:
    """``"pem"`` or ``"der"``: the encoding of a certificate or key file, from its content (a
    ``.key`` name says nothing about it)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            head = fh.read(64)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=str(p)) from None
    return "pem" if head.lstrip().startswith(b"-----BEGIN") else "der"


def certificate_uri(cert: x509.Certificate) -> str | None:
    """The (first) application URI in the certificate's subjectAltName, or None."""
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return None
    uris = san.get_values_for_type(x509.UniformResourceIdentifier)
    return uris[0] if uris else None


def fingerprint(cert: x509.Certificate | bytes) -> str:
    """SHA-256 fingerprint of a certificate (or its DER bytes), hex."""
    der = cert if isinstance(cert, bytes) else cert.public_bytes(serialization.Encoding.DER)
    return hashlib.sha256(der).hexdigest()


class TrustList:
    """An explicit set of trusted certificates (CA-less pinning).

    Built from files and directories: a directory contributes every ``*.der``, ``*.pem``,
    ``*.crt`` and ``*.cer`` file in it (not recursive).  A certificate is trusted when its
    DER bytes equal one of the list's, it is within its validity period, and (if asked) its
    subjectAltName carries the application URI the peer claims.
    """

    SUFFIXES = (".der", ".pem", ".crt", ".cer")

    def __init__(self, certificates: Iterable[x509.Certificate] = ()) -> None:
        self._by_fp = {fingerprint(c): c for c in certificates}

    @classmethod
    def from_paths(cls, paths: Iterable[str | Path]) -> TrustList:
        certs: list[x509.Certificate] = []
        for raw in paths:
            p = Path(raw)
            if p.is_dir():
                files = sorted(f for f in p.iterdir() if f.suffix.lower() in cls.SUFFIXES)
                certs.extend(load_certificate(f) for f in files)
            else:
                certs.append(load_certificate(p))
        return cls(certs)

    def __len__(self) -> int:
        return len(self._by_fp)

    def __contains__(self, cert: x509.Certificate | bytes) -> bool:
        return fingerprint(cert) in self._by_fp

    def check(self, cert: x509.Certificate, claimed_uri: str | None = None) -> str | None:
        """``None`` if ``cert`` is trusted, else a one-line reason."""
        subject = cert.subject.rfc4514_string()
        if cert not in self:
            return f"certificate {subject} (sha256 {fingerprint(cert)[:16]}...) is not in the trust list"
        now = _dt.datetime.now(_dt.UTC)
        if not (cert.not_valid_before_utc <= now <= cert.not_valid_after_utc):
            return f"certificate {subject} is outside its validity period"
        if claimed_uri is not None and claimed_uri != certificate_uri(cert):
            return (f"certificate {subject} is for {certificate_uri(cert)!r}, "
                    f"the peer claims {claimed_uri!r}")
        return None


# =========================================================================== Zenoh TLS

#: The identities of a deltaplan deployment: the common name (CN) of each one's client
#: certificate, which the router's access control (``shared.bus.access_policy``) matches.
ZENOH_IDENTITIES = ("operator", "console", "segmenter", "timescaler", "kinematics", "recorder",
                    "plc_gateway", "supervisor", "replay")
ZENOH_ROUTER = "router"
ZENOH_CA = "ca"


@dataclass(frozen=True)
class ZenohFiles:
    """One Zenoh identity: its certificate (PEM, signed by the deployment's CA) and key."""

    name: str
    cert: Path
    key: Path


def _ec_key():
    return ec.generate_private_key(ec.SECP256R1())


def _private_dir(out: Path) -> None:
    """Create ``out`` (and its parents) for keys: mode 0700; InputError naming it if that fails."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        os.chmod(out, 0o700)
    except OSError as exc:
        raise InputError(f"cannot create directory: {exc.strerror}", path=str(out)) from None


def _write_key(path: Path, key) -> None:
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(pem)
    os.chmod(path, 0o600)


def _check_name(name: str) -> str:
    if not name or any(c in name for c in "/\\,") or name.startswith(".") or not name.isprintable():
        raise InputError(f"identity name {name!r} must be a plain file name")
    return name


def make_zenoh_ca(*, days: int = 3650, name: str = "deltaplan Zenoh CA"):
    """A new CA for a deployment's Zenoh TLS: ECDSA P-256 key, self-signed certificate with
    basicConstraints cA=TRUE pathLen=0 and keyUsage keyCertSign + cRLSign only."""
    key = _ec_key()
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name),
                         x509.NameAttribute(NameOID.ORGANIZATION_NAME, "deltaplan")])
    now = _dt.datetime.now(_dt.UTC)
    cert = (
        x509.CertificateBuilder().subject_name(subject).issuer_name(subject)
        .public_key(key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(now - _dt.timedelta(minutes=5)).not_valid_after(now + _dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(
            digital_signature=False, content_commitment=False, key_encipherment=False,
            data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
            encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return cert, key


def _issuer_key(ca_cert: x509.Certificate) -> rsa.RSAPublicKey | ec.EllipticCurvePublicKey:
    """The CA's public key: RSA (what :func:`make_ca` makes) or EC."""
    key = ca_cert.public_key()
    if not isinstance(key, (rsa.RSAPublicKey, ec.EllipticCurvePublicKey)):
        raise InputError(f"the CA's key is {type(key).__name__}, not an RSA or EC key")
    return key


def make_zenoh_cert(name: str, ca_cert: x509.Certificate, ca_key, *, server: bool = False,
                    hosts: Sequence[str] | None = None, days: int = 365):
    """A certificate for the Zenoh identity ``name`` (its CN), signed by the CA: an end entity
    (cA=FALSE) with keyUsage digitalSignature and extendedKeyUsage clientAuth; ``server``
    adds serverAuth and subjectAltName DNS names / IP addresses ``hosts`` (what clients verify
    the router against: every name and address they connect to)."""
    _check_name(name)
    key = _ec_key()
    now = _dt.datetime.now(_dt.UTC)
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if server:
        usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
    builder = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name),
                                 x509.NameAttribute(NameOID.ORGANIZATION_NAME, "deltaplan")]))
        .issuer_name(ca_cert.subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - _dt.timedelta(minutes=5))
        .not_valid_after(min(now + _dt.timedelta(days=days), ca_cert.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(
            digital_signature=True, content_commitment=False, key_encipherment=False,
            data_encipherment=False, key_agreement=False, key_cert_sign=False, crl_sign=False,
            encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(_issuer_key(ca_cert)),
                       critical=False)
    )
    if server:
        san: list[x509.GeneralName] = []
        for host in (tuple(hosts) if hosts is not None else default_hosts()):
            try:
                san.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                san.append(x509.DNSName(host))
        if not san:
            raise InputError("the router certificate needs at least one host name or address")
        builder = builder.add_extension(x509.SubjectAlternativeName(san), critical=False)
    return builder.sign(ca_key, hashes.SHA256()), key


def zenoh_files(out_dir: str | Path, name: str) -> ZenohFiles:
    d = Path(out_dir)
    return ZenohFiles(name, d / f"{name}.pem", d / f"{name}.key")


def write_zenoh_set(out_dir: str | Path, identities: Iterable[str] = ZENOH_IDENTITIES, *,
                    hosts: Sequence[str] | None = None, days: int = 365,
                    overwrite: bool = False) -> list[ZenohFiles]:
    """The certificates of a deployment's Zenoh TLS in ``out_dir`` (created, mode 0700):

    * ``ca.pem`` / ``ca.key``: the CA (made if missing, else reused to sign new identities; its
      key signs, it is never given to a process);
    * ``router.pem`` / ``router.key``: the router's (serverAuth, SAN = ``hosts``: default
      localhost, 127.0.0.1, this host's name and ``router``, the compose service);
    * ``<identity>.pem`` / ``<identity>.key`` for each of ``identities``: CN = the identity.

    Refuses to replace an existing identity's files unless ``overwrite`` (which also makes a
    new CA).  Returns the router's and the identities' files, the CA's first."""
    out = Path(out_dir)
    names = [n.strip() for n in identities if n.strip()]
    for n in names:
        _check_name(n)
        if n in (ZENOH_CA, ZENOH_ROUTER):
            raise InputError(f"{n!r} is reserved (the CA and the router are always made)")
    if len(set(names)) != len(names):
        raise InputError(f"identity names repeat: {', '.join(names)}")
    ca = zenoh_files(out, ZENOH_CA)
    wanted = [zenoh_files(out, n) for n in [ZENOH_ROUTER, *names]]
    have_ca = ca.cert.exists() and ca.key.exists()
    if not overwrite:
        for files in wanted:
            if files.name == ZENOH_ROUTER and have_ca and files.cert.exists():
                continue                      # adding identities to a deployment
            for path in (files.cert, files.key):
                if path.exists():
                    raise InputError("exists; pass --force to replace it", path=str(path))
    _private_dir(out)
    if have_ca and not overwrite:
        ca_cert = load_certificate(ca.cert)
        ca_key = serialization.load_pem_private_key(ca.key.read_bytes(), password=None)
    else:
        ca_cert, ca_key = make_zenoh_ca(days=max(days, 3650))
        _write_key(ca.key, ca_key)
        ca.cert.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    written = [ca]
    router_hosts = tuple(hosts) if hosts is not None else tuple(dict.fromkeys(
        (*default_hosts(), ZENOH_ROUTER)))
    for files in wanted:
        server = files.name == ZENOH_ROUTER
        if server and have_ca and not overwrite and files.cert.exists():
            continue
        cert, key = make_zenoh_cert(files.name, ca_cert, ca_key, server=server,
                                    hosts=router_hosts if server else None, days=days)
        _write_key(files.key, key)
        files.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        written.append(files)
    return written


def common_name(cert: x509.Certificate) -> str:
    """The subject's (first) common name, or ``""``."""
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""
