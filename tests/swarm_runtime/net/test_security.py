"""Certificates, mutual TLS and the router ACL (swarm_runtime.net.security).

Every Zenoh test runs on loopback ``tls/127.0.0.1:<free port>`` with explicit endpoints;
sessions are always closed (``open_session`` context managers) and every wait is bounded.
"""

from __future__ import annotations

import argparse
import contextlib
import stat
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm_runtime.cli.nodes import add_certs_parser
from swarm_runtime.errors import LaunchError, SecurityError
from swarm_runtime.net.certs import make_certs
from swarm_runtime.net.security import access_control, tls_options
from swarm_runtime.net.transport import SessionConfig, free_tcp_port, open_session

RUN = "sec"
DRONES = 6
GUEST = "guest"  # CA-signed, but named in no ACL subject
WAIT_S = 5.0  # [s] bound on every wait for a delivery
GRACE_S = 0.3  # [s] extra time for messages that must not arrive
OPEN_TIMEOUT_MS = 2000  # [ms] bound on an intruder's TLS handshake


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    make_certs(out, DRONES, extra=("world", "router", "monitor", GUEST))
    return out


@pytest.fixture(scope="module")
def other_certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Certificates of another swarm (another CA) with the same identity names."""
    out = tmp_path_factory.mktemp("other")
    make_certs(out, DRONES)
    return out


def _load(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _router(certs: Path, name: str = "router") -> tuple[SessionConfig, str]:
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    options = {**tls_options(certs, name, listen=True, connect=False)}
    options["access_control"] = access_control(RUN, DRONES)
    return SessionConfig("router", listen=(endpoint,), options=options), endpoint


def _client(certs: Path, name: str, endpoint: str) -> SessionConfig:
    return SessionConfig(
        "client", connect=(endpoint,), options=tls_options(certs, name, False, True)
    )


@pytest.fixture(scope="module")
def router(certs: Path) -> Iterator[str]:
    """A router with the router certificate and the run's ACL; yields its endpoint."""
    config, endpoint = _router(certs)
    with open_session(config):
        yield endpoint


def _until(
    done: Callable[[], bool], timeout_s: float, step: Callable[[], Any] | None = None
) -> bool:
    """Poll ``done`` (calling ``step`` before each poll) until true or ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if step is not None:
            step()
        if done():
            return True
        time.sleep(0.02)
    return done()


def _collect(session: Any, key_expr: str) -> list[str]:
    """Keys of every sample ``session`` receives on ``key_expr``."""
    got: list[str] = []
    session.declare_subscriber(key_expr, lambda s: got.append(str(s.key_expr)))
    return got


def _warm_up(sub_session: Any, pub_session: Any, key: str) -> None:
    """Declare a subscriber on ``key`` after the real ones and put until it delivers.

    Declarations travel in order, so the subscribers declared before this one are then
    known to the publisher too (under deny-by-default nothing is sent before that).
    """
    got = _collect(sub_session, key)
    assert _until(lambda: bool(got), WAIT_S, lambda: pub_session.put(key, b"w")), (
        f"warm-up put on {key} never arrived within {WAIT_S} s"
    )


# ---------------------------------------------------------------- certificates


def test_make_certs_writes_every_identity(certs: Path) -> None:
    names = ["ca", *(f"drone-{i}" for i in range(DRONES)), "world", "router", "monitor"]
    for name in names:
        assert (certs / f"{name}.pem").is_file()
        key = certs / f"{name}-key.pem"
        assert key.read_text().startswith("-----BEGIN PRIVATE KEY-----")  # PKCS#8
        assert stat.S_IMODE(key.stat().st_mode) == 0o600


def test_leaf_fields_and_chain(certs: Path) -> None:
    ca = _load(certs / "ca.pem")
    ca_bc = ca.extensions.get_extension_for_class(x509.BasicConstraints)
    assert ca_bc.critical and ca_bc.value.ca
    leaf = _load(certs / "drone-3.pem")
    assert leaf.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "drone-3"
    bc = leaf.extensions.get_extension_for_class(x509.BasicConstraints)
    assert bc.critical and not bc.value.ca
    ku = leaf.extensions.get_extension_for_class(x509.KeyUsage).value
    assert ku.digital_signature and ku.key_encipherment and not ku.key_cert_sign
    eku = leaf.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert set(eku) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
    san = leaf.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    leaf.verify_directly_issued_by(ca)  # raises if the chain is wrong


def test_leaf_of_another_ca_does_not_verify(certs: Path, other_certs: Path) -> None:
    ca = _load(certs / "ca.pem")
    with pytest.raises((ValueError, InvalidSignature)):  # issuer name, then signature
        _load(other_certs / "drone-3.pem").verify_directly_issued_by(ca)


def test_make_certs_hosts_and_refusals(tmp_path: Path) -> None:
    out = tmp_path / "c"
    make_certs(out, 1, extra=(), hosts=("drone.lan", "10.0.0.7"))
    san = _load(out / "drone-0.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName)
    assert san.value.get_values_for_type(x509.DNSName) == ["drone.lan"]
    before = (out / "ca.pem").read_bytes()
    with pytest.raises(SecurityError, match="not empty"):
        make_certs(out, 1)
    assert (out / "ca.pem").read_bytes() == before  # nothing overwritten
    make_certs(out, 1, force=True)
    assert (out / "ca.pem").read_bytes() != before
    with pytest.raises(SecurityError, match="repeat"):
        make_certs(tmp_path / "d", 1, extra=("world", "world"))
    with pytest.raises(SecurityError, match="not a valid"):
        make_certs(tmp_path / "e", 1, extra=("ca",))
    with pytest.raises(SecurityError, match="host"):
        make_certs(tmp_path / "f", 1, hosts=("bad host",))


def test_cmd_certs_prints_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="swarm")
    add_certs_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "certs"
    args = parser.parse_args(["certs", "--drones", "3", "--out", str(out), "--host", "a.lan"])
    assert args.func(args) == 0
    line = capsys.readouterr().out.strip()
    assert "\n" not in line and "7 certificates" in line and "drone-0..drone-2" in line
    assert (out / "drone-2.pem").is_file() and (out / "monitor-key.pem").is_file()
    assert (out / "recorder.pem").is_file()
    with pytest.raises(SecurityError, match="--force"):
        args.func(args)


# ---------------------------------------------------------------- config builders


def test_tls_options(certs: Path) -> None:
    tls = "transport/link/tls/"
    router = tls_options(certs, "router", listen=True, connect=False)
    assert router["transport/link/protocols"] == ["tls"]
    assert router[tls + "enable_mtls"] is True and router[tls + "verify_name_on_connect"]
    assert router[tls + "listen_certificate"].endswith("router.pem")
    assert tls + "connect_certificate" not in router
    peer = tls_options(certs, "drone-1", listen=True, connect=True)
    assert peer[tls + "connect_private_key"].endswith("drone-1-key.pem")
    assert Path(peer[tls + "root_ca_certificate"]).is_absolute()
    with pytest.raises(SecurityError, match="swarm certs"):
        tls_options(certs, "drone-99", listen=False, connect=True)


def test_access_control_is_consistent() -> None:
    acl = access_control(RUN, 3)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rule_ids = [r["id"] for r in acl["rules"]]
    subject_ids = [s["id"] for s in acl["subjects"]]
    assert len(set(rule_ids)) == len(rule_ids) and len(set(subject_ids)) == len(subject_ids)
    for policy in acl["policies"]:
        assert set(policy["rules"]) <= set(rule_ids)
        assert set(policy["subjects"]) <= set(subject_ids)
    write = next(r for r in acl["rules"] if r["id"] == "drone-2/write")
    assert write["key_exprs"] == [f"swarm/{RUN}/drone/2/**", f"tele/{RUN}/drone/2/**"]
    assert write["flows"] == ["ingress"] and write["permission"] == "allow"
    with pytest.raises(SecurityError, match="run id"):
        access_control("a/b", 3)


# ---------------------------------------------------------------- over Zenoh


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_mutual_tls_delivers_an_allowed_put(certs: Path, router: str) -> None:
    key = f"swarm/{RUN}/drone/2/poses"
    with (
        open_session(_client(certs, "drone-1", router)) as s1,
        open_session(_client(certs, "drone-2", router)) as s2,
    ):
        got = _collect(s1, key)
        assert _until(lambda: bool(got), WAIT_S, lambda: s2.put(key, b"hello")), (
            f"no put on {key} arrived over mutual TLS within {WAIT_S} s"
        )
        assert set(got) == {key}


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_acl_drops_another_drones_estimates(certs: Path, router: str) -> None:
    own, forged = f"swarm/{RUN}/drone/5/poses", f"swarm/{RUN}/drone/3/poses"
    with (
        open_session(_client(certs, "drone-0", router)) as s0,
        open_session(_client(certs, "drone-5", router)) as s5,
    ):
        got = _collect(s0, f"swarm/{RUN}/drone/*/poses")
        _warm_up(s0, s5, f"swarm/{RUN}/drone/5/state")
        pub_forged, pub_own = s5.declare_publisher(forged), s5.declare_publisher(own)
        for _ in range(50):
            pub_forged.put(b"forged")  # raises nothing: the router drops it silently
            pub_own.put(b"own")
        # one link, in order: once drone 5's 50th own put is in, every forged one would be
        _until(lambda: got.count(own) >= 50, WAIT_S)
        time.sleep(GRACE_S)
        assert (got.count(own), got.count(forged)) == (50, 0)


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_acl_guards_the_world_feed_and_liveliness(certs: Path, router: str) -> None:
    sensors = f"sim/{RUN}/drone/3/sensors"
    with (
        open_session(_client(certs, "drone-3", router)) as s3,
        open_session(_client(certs, "drone-5", router)) as s5,
        open_session(_client(certs, "world", router)) as world,
        open_session(_client(certs, "monitor", router)) as monitor,
    ):
        feed: list[bytes] = []
        s3.declare_subscriber(sensors, lambda s: feed.append(s.payload.to_bytes()))
        truth = _collect(s3, f"sim/{RUN}/truth")  # a drone may not see ground truth
        alive: list[str] = []
        s3.liveliness().declare_subscriber(
            f"swarm/{RUN}/alive/*", lambda s: alive.append(str(s.key_expr)), history=True
        )
        _warm_up(s3, world, f"sim/{RUN}/control")
        tokens = [s5.liveliness().declare_token(f"swarm/{RUN}/alive/{k}") for k in (3, 5)]
        for _ in range(20):
            s5.put(sensors, b"forged")
            monitor.put(sensors, b"monitor")
            world.put(f"sim/{RUN}/truth", b"truth")
            world.put(sensors, b"world")
        assert _until(lambda: len(feed) >= 20 and bool(alive), WAIT_S)
        time.sleep(GRACE_S)
        assert feed == [b"world"] * 20
        assert truth == [] and alive == [f"swarm/{RUN}/alive/5"]
        del tokens


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_a_certificate_named_in_no_subject_gets_nothing(certs: Path, router: str) -> None:
    key = f"swarm/{RUN}/drone/1/poses"
    with (
        open_session(_client(certs, "drone-0", router)) as s0,
        open_session(_client(certs, "drone-1", router)) as s1,
        open_session(_client(certs, GUEST, router)) as guest,
    ):
        guest_got: list[bytes] = []
        guest.declare_subscriber(
            f"swarm/{RUN}/**", lambda s: guest_got.append(s.payload.to_bytes())
        )
        got: list[bytes] = []
        s0.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
        _warm_up(s0, s1, f"swarm/{RUN}/drone/1/state")
        for _ in range(20):
            guest.put(key, b"guest")
            s1.put(key, b"drone-1")
        assert _until(lambda: len(got) >= 20, WAIT_S)
        time.sleep(GRACE_S)
        assert got == [b"drone-1"] * 20
        # a session hears its own puts locally; nothing of drone 1's reaches the guest
        assert guest_got == [b"guest"] * 20


def _intruder(kind: str, certs: Path, other: Path, endpoint: str) -> SessionConfig:
    """A client that must not get in: no certificate, another CA's, or plain TCP."""
    if kind == "plain-tcp":
        return SessionConfig("client", connect=(endpoint.replace("tls/", "tcp/"),))
    if kind == "ca-only":  # trusts our CA, presents no certificate
        options = tls_options(certs, "drone-0", listen=False, connect=False)
        options["transport/link/tls/enable_mtls"] = False
    else:  # "other-ca": a drone certificate signed by another swarm's CA
        options = tls_options(other, "drone-0", listen=False, connect=True)
        options["transport/link/tls/root_ca_certificate"] = str(certs / "ca.pem")
    options["transport/unicast/open_timeout"] = OPEN_TIMEOUT_MS
    return SessionConfig("client", connect=(endpoint,), options=options)


@pytest.mark.slow
@pytest.mark.timeout(30)
@pytest.mark.parametrize("kind", ["ca-only", "other-ca", "plain-tcp"])
def test_a_client_without_a_valid_certificate_cannot_connect(
    kind: str, certs: Path, other_certs: Path, router: str
) -> None:
    t0 = time.monotonic()
    with (
        pytest.raises(LaunchError, match="Unable to connect"),
        open_session(_intruder(kind, certs, other_certs, router)),
    ):
        pass
    assert time.monotonic() - t0 < OPEN_TIMEOUT_MS / 1000 + 1.0


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_a_drone_refuses_a_router_of_another_ca(certs: Path, other_certs: Path) -> None:
    config, endpoint = _router(other_certs)
    with open_session(config), pytest.raises(LaunchError, match="Unable to connect"):
        conf = _client(certs, "drone-0", endpoint)
        with open_session(conf):
            pass


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_in_peer_mode_the_receivers_acl_drops_forgeries(certs: Path) -> None:
    a, b = (f"tls/127.0.0.1:{free_tcp_port()}" for _ in range(2))
    acl = {"access_control": access_control(RUN, DRONES)}
    conf0 = SessionConfig(
        "peer", listen=(a,), options={**tls_options(certs, "drone-0", True, True), **acl}
    )
    opts5 = tls_options(certs, "drone-5", True, True)
    conf5 = SessionConfig("peer", listen=(b,), connect=(a,), options=opts5)
    own, forged = f"swarm/{RUN}/drone/5/poses", f"swarm/{RUN}/drone/3/poses"
    with contextlib.ExitStack() as stack:
        s0 = stack.enter_context(open_session(conf0))
        s5 = stack.enter_context(open_session(conf5))  # no ACL of its own: sends anything
        got = _collect(s0, f"swarm/{RUN}/drone/*/poses")
        _warm_up(s0, s5, f"swarm/{RUN}/drone/5/state")
        for _ in range(20):
            s5.put(forged, b"forged")
            s5.put(own, b"own")
        _until(lambda: got.count(own) >= 20, WAIT_S)
        time.sleep(GRACE_S)
        assert (got.count(own), got.count(forged)) == (20, 0)
