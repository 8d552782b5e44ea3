"""swarm monitor's table from telemetry alone (no network: the bus is never used)."""

from __future__ import annotations

import numpy as np

from swarm_runtime.run.monitor import Monitor
from swarm_runtime.wire import TelemetryMsg


def test_the_table_shows_the_neighbours_still_initializing() -> None:
    mon = Monitor(bus=None, run_id="r")  # type: ignore[arg-type]
    tel = TelemetryMsg(
        frame=4,
        drone=1,
        t_est=np.zeros((3, 3)),
        var=np.zeros(3),
        assignment=np.full(3, -1),
        latency_ms=2.0,
        initializing=2,
    )
    mon._on_telemetry(tel)
    head, row = mon.lines()
    assert head.split()[-1] == "init" and row.split()[-1] == "2" and row.split()[0] == "1"
