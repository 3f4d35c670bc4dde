"""Credentials of a secured fleet: a certificate authority, TLS certificates and user passwords.

``python deploy/gen_certs.py`` writes them for a deployment; the deployment tests make a
throw-away set per test. Certificates are ECDSA P-256, keys are PKCS#8 PEM files (what zenoh's
rustls links load), every certificate names its holder in the subject common name, which the
router's access-control list can match (``cert_common_names``).

The ``cryptography`` package is needed only here (``pip install 'evofleet[deploy]'``, also in
the ``dev`` extra); it is imported when a certificate is made, so the rest of evofleet runs
without it.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import re
import secrets
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "ROLE_TEMPLATES",
    "CertificateFiles",
    "issue_certificate",
    "make_authority",
    "render_template",
    "role_of",
    "write_fleet",
    "write_user_dictionary",
]

DEFAULT_DAYS = 825
"""Validity of an issued certificate, in days; the router closes a link whose certificate
expires (``close_link_on_expiration``), so issue new ones before."""


@dataclass(frozen=True)
class CertificateFiles:
    """Where one certificate and its private key were written."""

    certificate: Path
    """PEM certificate (for the CA: the ``root_ca_certificate`` every node trusts)."""
    private_key: Path
    """PEM PKCS#8 private key, readable by its owner only."""
    common_name: str
    """Subject common name: the holder's name, matched by ``cert_common_names`` in the ACL."""


def make_authority(directory: Path, name: str = "evofleet fleet CA",
                   days: int = 3650) -> CertificateFiles:
    """A new self-signed CA in ``directory`` (``ca.pem``, ``ca-key.pem``)."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    key = _new_key()
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    builder = (_builder(subject, subject, key.public_key(), days)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(_usage(ca=True), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                              critical=False))
    return _write(directory, "ca", name, builder, key, key)


def issue_certificate(authority: CertificateFiles, directory: Path, common_name: str,
                      hosts: Iterable[str] = (), days: int = DEFAULT_DAYS) -> CertificateFiles:
    """A certificate for ``common_name`` signed by ``authority``, good for server and client.

    ``hosts`` are the DNS names and IP addresses a connecting side will dial (a router's
    certificate must name them: zenoh verifies the name on connect); every certificate also
    serves as a client certificate under mutual TLS. Files: ``<common_name>.pem`` and
    ``<common_name>-key.pem``.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    ca_cert = x509.load_pem_x509_certificate(authority.certificate.read_bytes())
    ca_key = serialization.load_pem_private_key(authority.private_key.read_bytes(), None)
    key = _new_key()
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    names = _subject_alternative_names([*hosts] or [common_name])
    builder = (_builder(subject, ca_cert.subject, key.public_key(), days)
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(_usage(ca=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                     ExtendedKeyUsageOID.CLIENT_AUTH]),
                              critical=False)
               .add_extension(x509.SubjectAlternativeName(names), critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                   ca_cert.public_key()), critical=False))  # type: ignore[arg-type]
    return _write(directory, common_name, common_name, builder, key, ca_key)


def write_user_dictionary(path: Path, users: Iterable[str] | Mapping[str, str]
                          ) -> dict[str, str]:
    """Write zenoh's ``usrpwd`` dictionary file (``user:password`` lines, mode 0600).

    ``users`` maps names to passwords, or lists names that get a random password each.
    Returns the names and passwords written (hand each to its component's config).
    """
    chosen = (dict(users) if isinstance(users, Mapping)
              else {name: secrets.token_urlsafe(24) for name in users})
    for name, password in chosen.items():
        if not name or ":" in name or "\n" in name + password:
            raise ValueError(f"user {name!r}: names and passwords may not contain ':' or a "
                             "newline, and names may not be empty")
    _write_private(path, "".join(f"{name}:{password}\n" for name, password in chosen.items())
                   .encode())
    return chosen


ROLE_TEMPLATES = {"router": "router.json5", "coordinator": "coordinator.json5",
                  "memo": "memo.json5", "monitor": "monitor.json5", "worker": "worker.json5",
                  "agent": "agent.json5"}
"""The config template (in deploy/router/) of each role."""


def role_of(user: str) -> str:
    """The role a user name stands for: ``worker-3`` -> worker, ``agent-arm1`` -> agent."""
    role = user.split("-", 1)[0]
    if role not in ROLE_TEMPLATES or (role in ("worker", "agent")) != ("-" in user):
        raise ValueError(f"user {user!r} names no role: use router, coordinator, memo, "
                         "monitor, worker-<n> or agent-<robot>")
    return role


def render_template(text: str, values: Mapping[str, str | Sequence[str]]) -> str:
    """Fill the ``@NAME@`` placeholders of a config template (comment lines stay as they are).

    A string value replaces ``@NAME@`` inside a JSON string; a list value replaces the whole
    string ``"@NAME@"`` by its items, so ``usernames: ["@WORKERS@"]`` becomes a list of names.
    A placeholder left without a value is an error (the config would name a file ``@CERTS@``).
    """
    lines = text.splitlines(keepends=True)
    for index, line in enumerate(lines):
        if not line.lstrip().startswith("//"):
            lines[index] = _fill(line, values)
    left = sorted({name for line in lines if not line.lstrip().startswith("//")
                   for name in re.findall(r"@([A-Z_]+)@", line)})
    if left:
        raise ValueError(f"no value for the placeholder(s) {', '.join(left)}")
    return "".join(lines)


def _fill(line: str, values: Mapping[str, str | Sequence[str]]) -> str:
    for name, value in values.items():
        if isinstance(value, str):
            line = line.replace(f"@{name}@", json.dumps(value)[1:-1])
        else:
            line = line.replace(f'"@{name}@"', ", ".join(json.dumps(v) for v in value))
    return line


def write_fleet(out: Path, templates: Path, run: str, router_hosts: Sequence[str],
                users: Sequence[str], certs_path: str | None = None) -> dict[str, Path]:
    """Credentials and one rendered config per user of a fleet, under ``out``.

    Writes ``out/certs/`` (``ca.pem``, ``ca-key.pem``, ``<user>.pem``, ``<user>-key.pem``,
    ``users.txt``) and ``out/<user>.json5``; ``certs_path`` is where ``certs/`` will lie on the
    hosts (default: where it was written). The router certificate names every
    ``router_hosts`` entry, and the first one is what the clients dial. Returns user -> config.
    """
    names = ["router", *[u for u in users if u != "router"]]
    workers = [u for u in names if role_of(u) == "worker"]
    if not workers:
        raise ValueError("a fleet needs at least one worker (a user worker-<n>)")
    certs = out / "certs"
    authority = make_authority(certs)
    for user in names:
        issue_certificate(authority, certs, user,
                          router_hosts if role_of(user) == "router" else ())
    passwords = write_user_dictionary(certs / "users.txt", names)
    values: dict[str, str | Sequence[str]] = {
        "CERTS": certs_path or str(certs.resolve()), "RUN": run, "ROUTER": router_hosts[0],
        "ROUTER_PASSWORD": passwords["router"],
        "WORKERS": workers}
    configs = {}
    for user in names:
        text = (templates / ROLE_TEMPLATES[role_of(user)]).read_text()
        configs[user] = out / f"{user}.json5"
        _write_private(configs[user], render_template(
            text, {**values, "USER": user, "PASSWORD": passwords[user]}).encode())
    return configs


# ------------------------------------------------------------------ internals
def _new_key() -> Any:
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _builder(subject: Any, issuer: Any, public_key: Any, days: int) -> Any:
    from cryptography import x509

    # Back-dated a little so that a host whose clock lags still accepts a fresh certificate.
    now = datetime.datetime.now(datetime.UTC)
    return (x509.CertificateBuilder()
            .subject_name(subject).issuer_name(issuer).public_key(public_key)
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(hours=1))
            .not_valid_after(now + datetime.timedelta(days=days)))


def _usage(ca: bool) -> Any:
    from cryptography import x509

    return x509.KeyUsage(digital_signature=not ca, content_commitment=False,
                         key_encipherment=False, data_encipherment=False, key_agreement=False,
                         key_cert_sign=ca, crl_sign=ca, encipher_only=False,
                         decipher_only=False)


def _subject_alternative_names(hosts: Iterable[str]) -> list[Any]:
    from cryptography import x509

    names: list[Any] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def _write(directory: Path, stem: str, common_name: str, builder: Any, key: Any,
           signing_key: Any) -> CertificateFiles:
    from cryptography.hazmat.primitives import hashes, serialization

    certificate = builder.sign(signing_key, hashes.SHA256())
    directory.mkdir(parents=True, exist_ok=True)
    cert_path, key_path = directory / f"{stem}.pem", directory / f"{stem}-key.pem"
    cert_path.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    _write_private(key_path, key.private_bytes(serialization.Encoding.PEM,
                                               serialization.PrivateFormat.PKCS8,
                                               serialization.NoEncryption()))
    return CertificateFiles(cert_path, key_path, common_name)


def _write_private(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as handle:
        handle.write(data)
    os.chmod(path, 0o600)  # an existing file keeps its old mode through os.open
