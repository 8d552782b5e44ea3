"""Bus over real Zenoh sessions (one router, two clients, in this process): own puts
skipped, arrival times, router stamps."""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta

from swarm_runtime.net.transport import (
    MAX_STAMP_DELAY_S,
    Bus,
    SessionConfig,
    free_tcp_port,
    open_session,
    stamp_delay_s,
)


class _Stamp:
    def __init__(self, ago_s: float) -> None:
        self.t = datetime.now(UTC) - timedelta(seconds=ago_s)

    def get_time(self) -> datetime:
        return self.t


def test_stamp_delay_is_trusted_only_within_bounds() -> None:
    assert stamp_delay_s(None) == 0.0
    assert 0.049 < stamp_delay_s(_Stamp(0.05)) < 0.5  # type: ignore[arg-type]
    assert stamp_delay_s(_Stamp(-0.2)) == 0.0  # type: ignore[arg-type]  # clock ahead
    assert stamp_delay_s(_Stamp(MAX_STAMP_DELAY_S + 4.0)) == 0.0  # type: ignore[arg-type]


def test_own_puts_are_counted_on_the_wire_and_not_queued() -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    client = SessionConfig(mode="client", connect=(ep,))
    with (
        open_session(SessionConfig(mode="router", listen=(ep,))),
        open_session(client) as za,
        open_session(client) as zb,
    ):
        a, b = Bus(za), Bus(zb)
        try:
            a.subscribe("t/*/x", "x", skip_key="t/0/x", stamped=True)
            time.sleep(0.3)  # the subscription reaches the router
            before = time.monotonic()
            a.put("t/0/x", b"own", "x")
            b.put("t/1/x", b"other", "x")
            item = a.get(2.0)
            assert item is not None and item.key == "t/1/x" and item.payload == b"other"
            assert before - 0.05 <= item.arrived <= time.monotonic()
            assert a.get(0.3) is None and a.pending("x") == 0
            assert a.wire.totals()["x"][3] == 2  # both samples crossed into the session
        finally:
            a.close()
            b.close()
