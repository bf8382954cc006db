"""Zenoh's own transport security for a team: mutual TLS and access control.

:func:`make_team_tls` writes a private certificate authority for the team (EC P-256, the
``cryptography`` package), one certificate per member (``leader``, ``robot-<id>``,
``operator``; each valid for 127.0.0.1 and localhost, for server and client use) and a Zenoh
JSON5 config per member, to pass as ``--zenoh-config`` with ``tls/`` endpoints:

- every member: ``transport/link/tls`` with the team CA as the only root, mutual TLS on (a peer
  without a certificate of the team CA cannot even connect);
- the leader: ``access_control`` with default deny; robot ``r`` (certificate common name
  ``robot-<r>``) may only publish under ``mrslam/<team>/robot/<r>/``, subscribe to its own acks
  and query the mission and the global map; the operator may only query the global map.

This sits under the message authentication of :mod:`mrslam.net.schema` (which holds without
TLS); TLS adds confidentiality on the wire and keeps strangers off the session.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
from pathlib import Path
from typing import Any

from mrslam.errors import NetworkError


def _write_secret(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _certificates(out: Path, names: list[str], days: int, hosts: tuple[str, ...] = ()) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    def pem_key(k: ec.EllipticCurvePrivateKey) -> bytes:
        return k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                               serialization.NoEncryption())

    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "mrslam team CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(start).not_valid_after(end)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False,
                                       data_encipherment=False, key_agreement=False,
                                       encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    (out / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    _write_secret(out / "ca.key", pem_key(ca_key))
    alt: list[x509.GeneralName] = [x509.DNSName("localhost"),
                                   x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    for h in hosts:  # the names and addresses the members are reached at (checked on connect)
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            alt.append(x509.DNSName(h))
    san = x509.SubjectAlternativeName(alt)
    usage = x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                   ExtendedKeyUsageOID.CLIENT_AUTH])
    for name in names:
        k = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(ca_name).public_key(k.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(san, critical=False).add_extension(usage, critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .sign(ca_key, hashes.SHA256()))
        (out / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _write_secret(out / f"{name}.key", pem_key(k))


def _tls_block(out: Path, name: str) -> dict[str, Any]:
    d = out.resolve()
    return {"root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True,
            "listen_private_key": str(d / f"{name}.key"),
            "listen_certificate": str(d / f"{name}.pem"),
            "connect_private_key": str(d / f"{name}.key"),
            "connect_certificate": str(d / f"{name}.pem"),
            "verify_name_on_connect": True}


def leader_access_control(team: str, robots: list[int]) -> dict[str, Any]:
    """Zenoh access control for the leader's session (default deny)."""
    base = f"mrslam/{team}"
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def member(sid: str, cn: str, grants: list[tuple[str, list[str], list[str]]]) -> None:
        ids = []
        for i, (flow, messages, keys) in enumerate(grants):
            rid = f"{sid}_{i}"
            rules.append({"id": rid, "messages": messages, "flows": [flow],
                          "permission": "allow", "key_exprs": keys})
            ids.append(rid)
        subjects.append({"id": sid, "cert_common_names": [cn]})
        policies.append({"rules": ids, "subjects": [sid]})

    for r in robots:
        mine = f"{base}/robot/{r}/**"
        member(f"robot_{r}", f"robot-{r}", [
            ("ingress", ["put"], [mine]),
            ("ingress", ["declare_subscriber"], [f"{base}/ack/{r}"]),
            ("ingress", ["query"], [f"{base}/mission", f"{base}/global_map"]),
            ("egress", ["put"], [f"{base}/ack/{r}"]),
            ("egress", ["reply", "declare_queryable"], [f"{base}/mission",
                                                         f"{base}/global_map"]),
            ("egress", ["declare_subscriber"], [mine, f"{base}/robot/**"]),
        ])
    member("operator", "operator", [
        ("ingress", ["query"], [f"{base}/global_map"]),
        ("egress", ["reply", "declare_queryable"], [f"{base}/global_map"]),
    ])
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def check_hosts(hosts: tuple[str, ...]) -> None:
    """Each of ``hosts`` a host name or an IP address (one line naming a bad one)."""
    for h in hosts:
        if not h or len(h) > 253 or (any(c.isspace() or c in "/,*:@" for c in h) and not _is_ip(h)):
            raise NetworkError(f"--host: a host name or IP address, got {h!r}")


def _is_ip(h: str) -> bool:
    try:
        ipaddress.ip_address(h)
    except ValueError:
        return False
    return True


def make_team_tls(out: Path, robots: list[int], team: str = "team", days: int = 30,
                  hosts: tuple[str, ...] = ()) -> dict[str, Path]:
    """Certificates and Zenoh configs for a team (``robots``: the follower ids; ``hosts``: host
    names or addresses the members are reached at besides localhost / 127.0.0.1, written into
    every certificate's subject alternative names). Returns the config file of each member:
    ``leader``, ``robot-<id>``, ``operator``."""
    if not robots or any(r < 1 for r in robots):
        raise NetworkError(f"--robots: follower ids are >= 1, got {robots}")
    check_hosts(hosts)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        names = ["leader", "operator", *[f"robot-{r}" for r in robots]]
        _certificates(out, names, days, tuple(hosts))
        configs = {}
        for name in names:
            cfg: dict[str, Any] = {"transport": {"link": {"tls": _tls_block(out, name)}}}
            if name == "leader":
                cfg["access_control"] = leader_access_control(team, robots)
            path = out / f"{name}.json5"
            path.write_text(json.dumps(cfg, indent=2) + "\n")
            configs[name] = path
    except OSError as exc:
        raise NetworkError(f"{out}: cannot write the team's certificates ({exc.strerror or exc})"
                           ) from None
    return configs
