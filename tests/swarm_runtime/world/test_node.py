"""The world process's realtime clock, over real Zenoh sessions in this process."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

from swarm_runtime.net.transport import Bus, SessionConfig, free_tcp_port, open_session
from swarm_runtime.scenario import load_scenario
from swarm_runtime.wire import keys
from swarm_runtime.wire.keys import Topic
from swarm_runtime.world.feed import FeedFrame, world_feed
from swarm_runtime.world.node import WorldStats, run_world

SLOW_FIRST_S = 0.4  # [s] frame 0 takes this long to compute: four periods at 10 Hz


def test_the_realtime_clock_starts_when_frame_0_is_out() -> None:
    """A slow first frame (the forest, the first ray casts) must not squeeze the next
    frames together: each follows the one before by about a period."""
    sc = load_scenario(
        "scenarios/demo.yaml", ["mode=realtime", "duration_s=0.6", "network.run_id=clock"]
    )
    run = sc.network.run_id

    def feed() -> Iterator[FeedFrame]:
        for k, ff in enumerate(world_feed(sc)):
            if k == 0:
                time.sleep(SLOW_FIRST_S)
            yield ff

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    client = SessionConfig(mode="client", connect=(ep,))
    stats: list[WorldStats] = []
    with open_session(SessionConfig(mode="router", listen=(ep,))), open_session(client) as zs:
        bus = Bus(zs)
        world = threading.Thread(
            target=lambda: stats.append(run_world(sc, client, run, feed())), daemon=True
        )
        try:
            bus.subscribe(keys.truth(run), Topic.TRUTH)
            for j in range(sc.n_drones):  # stand in for the agents
                bus.declare_token(keys.alive(run, j))
            world.start()
            arrived: list[float] = []
            deadline = time.monotonic() + 30.0
            while len(arrived) < sc.n_frames and time.monotonic() < deadline:
                item = bus.get(0.5)
                if item is not None:
                    arrived.append(time.monotonic())
            world.join(timeout=30.0)
        finally:
            bus.close()
    assert not world.is_alive() and stats and stats[0].frames == sc.n_frames
    assert len(arrived) == sc.n_frames == 6
    gaps = [b - a for a, b in zip(arrived, arrived[1:], strict=False)]
    assert min(gaps) > 0.5 * sc.dt_s, gaps  # before: frames 0-3 came at once
    assert stats[0].deadline_misses == 0
