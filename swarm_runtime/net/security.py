"""Mutual TLS and access control for a swarm: identities, link options, the router ACL.

Three pieces, each a pure builder the CLI wires together (see docs/security.md):

- :func:`swarm_runtime.net.certs.make_certs` writes a private CA and one leaf certificate
  per identity (``drone-0`` .. ``drone-{N-1}``, ``world``, ``router``, ``monitor``,
  ``recorder``); the identity is the certificate's common name, which is what Zenoh's ACL matches
  (``cert_common_names``).
- :func:`tls_options` gives the ``transport/link/...`` entries of one process's Zenoh
  config (``SessionConfig.options``): TLS only, mutual authentication, names verified.
- :func:`access_control` gives the ``access_control`` section the router enforces: deny by
  default; a drone writes only its own keys, the world only ``sim/``, the monitor nothing.

Facts this follows (measured with zenoh 1.10.2, shared/reference/ZENOH.md "Security"):
the CA needs ``basicConstraints=critical,CA:TRUE``; leaves need ``CA:FALSE``, keyUsage
digitalSignature+keyEncipherment, extendedKeyUsage serverAuth+clientAuth and a SAN that
matches the endpoint host; PKCS#8 keys load. Under ``default_permission: "deny"`` the
router must also let subscriber declarations out (egress), or publishers never learn of
a subscriber and send nothing. A denied put raises nothing at the sender.
"""

from __future__ import annotations

import datetime as dt
import logging
import re
from pathlib import Path
from typing import Any

from swarm_runtime.errors import SecurityError

log = logging.getLogger(__name__)

CA_NAME = "ca"
WORLD = "world"
ROUTER = "router"
MONITOR = "monitor"
RECORDER = "recorder"
DEFAULT_EXTRA = (WORLD, ROUTER, MONITOR, RECORDER)
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
CA_DAYS = 3650  # [days] validity of the CA
LEAF_DAYS = 365  # [days] validity of a leaf certificate
CLOCK_SKEW = dt.timedelta(minutes=5)  # not_before is backdated by this much

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_CHUNK_RE = re.compile(r"^[^/*$#?]+$")  # one verbatim key-expression chunk


def drone_identity(drone: int) -> str:
    """The certificate common name of agent ``drone`` (``drone-3``)."""
    return f"drone-{drone}"


def cert_paths(certs_dir: Path, name: str) -> tuple[Path, Path]:
    """(certificate, private key) file of identity ``name`` in ``certs_dir``."""
    return certs_dir / f"{name}.pem", certs_dir / f"{name}-key.pem"


def identities(drones: int, extra: tuple[str, ...] = DEFAULT_EXTRA) -> list[str]:
    """Every leaf identity of a swarm of ``drones`` agents, drones first."""
    if drones < 0:
        raise SecurityError(f"--drones must be >= 0, got {drones}")
    names = [drone_identity(i) for i in range(drones)] + list(extra)
    for name in names:
        if not _NAME_RE.match(name) or name == CA_NAME:
            raise SecurityError(
                f"identity {name!r} is not a valid certificate name: use letters, digits, "
                f"'-', '_' or '.', not {CA_NAME!r}"
            )
    if len(set(names)) != len(names):
        raise SecurityError(f"identity names repeat: {names}; give each extra a unique name")
    return names


def tls_options(certs_dir: Path, name: str, listen: bool, connect: bool) -> dict[str, Any]:
    """Zenoh config entries for identity ``name`` to talk TLS only, mutually authenticated.

    listen: the process listens (router, peer) and presents its certificate to callers.
    connect: the process connects (client, peer) and presents its certificate when asked.
    Endpoints must then be ``tls/HOST:PORT`` with HOST one of the certificates' SAN hosts.
    Put the result in ``SessionConfig.options``. Raises SecurityError if a file is missing.
    """
    certs_dir = Path(certs_dir).resolve()
    ca_path = cert_paths(certs_dir, CA_NAME)[0]
    cert_path, key_path = cert_paths(certs_dir, name)
    for path in (ca_path, cert_path, key_path):
        if not path.is_file():
            raise SecurityError(
                f"{path} is missing: make certificates with `swarm certs --out {certs_dir}` "
                f"and check that --identity {name!r} is one of them"
            )
    tls = "transport/link/tls/"
    opts: dict[str, Any] = {
        "transport/link/protocols": ["tls"],  # no plain tcp/udp link can be opened
        tls + "root_ca_certificate": str(ca_path),
        tls + "enable_mtls": True,
        tls + "verify_name_on_connect": True,
    }
    if listen:
        opts[tls + "listen_certificate"] = str(cert_path)
        opts[tls + "listen_private_key"] = str(key_path)
    if connect:
        opts[tls + "connect_certificate"] = str(cert_path)
        opts[tls + "connect_private_key"] = str(key_path)
    return opts


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    }


_SUBSCRIBE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_RECEIVE = ["put", "delete", "liveliness_token"]
_WRITE = ["put", "delete"]


def _read_rules(rule_id: str, key_exprs: list[str]) -> list[dict[str, Any]]:
    """Subscribe to ``key_exprs`` (ingress) and receive what is published there (egress)."""
    return [
        _rule(f"{rule_id}/subscribe", "ingress", _SUBSCRIBE, key_exprs),
        _rule(f"{rule_id}/receive", "egress", _RECEIVE, key_exprs),
    ]


def _policy(subject: str, rules: list[dict[str, Any]], *extra: str) -> dict[str, Any]:
    return {"id": subject, "rules": [r["id"] for r in rules], "subjects": [subject, *extra]}


def _role_rules(run_id: str, names: list[str]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Rules and policies shared by everyone, and those of the world and the monitor."""
    sim, swarm, tele = f"sim/{run_id}", f"swarm/{run_id}", f"tele/{run_id}"
    space = [f"{sim}/**", f"{swarm}/**", f"{tele}/**"]
    everyone = [_rule("learn-subscribers", "egress", ["declare_subscriber"], space)]
    world = [
        _rule("world/write", "ingress", _WRITE, [f"{sim}/**"]),
        *_read_rules("world/read", [f"{tele}/**", f"{swarm}/alive/**"]),
    ]
    monitor = _read_rules("monitor/read", space)
    shared = _read_rules("drone/read", [f"{swarm}/**", f"{sim}/control"])
    policies = [
        {"id": "everyone", "rules": ["learn-subscribers"], "subjects": names},
        _policy(WORLD, world),
        _policy(MONITOR, monitor, ROUTER, RECORDER),
    ]
    return everyone + world + monitor + shared, policies


def _drone_rules(run_id: str, k: int) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Rules of drone ``k`` (its writes, its token, its sensors) and its policy."""
    me, swarm = drone_identity(k), f"swarm/{run_id}"
    own = [f"{swarm}/drone/{k}/**", f"tele/{run_id}/drone/{k}/**"]
    rules = [
        _rule(f"{me}/write", "ingress", _WRITE, own),
        _rule(f"{me}/alive", "ingress", ["liveliness_token"], [f"{swarm}/alive/{k}"]),
        *_read_rules(f"{me}/sensors", [f"sim/{run_id}/drone/{k}/**"]),
    ]
    policy = _policy(me, rules)
    policy["rules"] = ["drone/read/subscribe", "drone/read/receive", *policy["rules"]]
    return rules, policy


def access_control(run_id: str, drones: int) -> dict[str, Any]:
    """The ``access_control`` config section for the router of run ``run_id``.

    Deny by default; subjects are matched by certificate common name:

    - ``drone-k`` puts/deletes only on ``swarm/<run>/drone/k/**`` and
      ``tele/<run>/drone/k/**``, declares only the token ``swarm/<run>/alive/k``, reads
      ``swarm/<run>/**``, its own sensors ``sim/<run>/drone/k/**`` and ``sim/<run>/control``
      (not the ground truth, nor other drones' sensors);
    - ``world`` puts on ``sim/<run>/**``, reads ``tele/<run>/**`` and the liveliness tokens;
    - ``monitor`` only reads ``sim/``, ``swarm/`` and ``tele/`` of the run; so do the
      ``recorder`` (``swarm record``) and a remote ``router`` identity (a peer-mode
      launcher recording the run: a router sees all traffic anyway); none writes;
    - everyone is told about subscribers in the run's namespaces (egress
      ``declare_subscriber``), without which publishers under deny-by-default send nothing.

    Any other CA-signed certificate may connect but is denied everything.
    Insert the result under the config key ``"access_control"``.
    """
    if not _CHUNK_RE.match(run_id):
        raise SecurityError(
            f"run id {run_id!r} cannot be used in ACL key expressions: use one key chunk "
            "without '/', '*', '$', '#' or '?'"
        )
    names = identities(drones, DEFAULT_EXTRA)
    rules, policies = _role_rules(run_id, names)
    for k in range(drones):
        drone_rules, policy = _drone_rules(run_id, k)
        rules += drone_rules
        policies.append(policy)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": name, "cert_common_names": [name]} for name in names],
        "policies": policies,
    }
