"""Communication load per agent against drone count, for each wire encoding.

    .venv/bin/python benchmarks/comm.py            # 4, 8, 16, 32 drones; plot runs/bench/comm.png
    .venv/bin/python benchmarks/comm.py --quick    # 4 and 8 drones, a few frames (CI)

Every drone runs the real agent code in one process (agents.lockstep, the offline driver's message
flow: lockstep, no loss, the state every STATE_PERIOD_FRAMES frames). Every published message is
sized in *every* encoding with the meter's transmit rule (``metering.wire_bytes``: payload
+ TX overhead; a declared publisher's key does not travel with each put), so the
encodings are compared on the same messages; the receivers decode compact. Up to 16
drones, two more runs whose receivers decode float32 and float64 give the RPE of each
encoding.

Rates are per agent in steady state: mean bytes per message x messages per second (PVO and
poses at the frame rate, the state at rate / STATE_PERIOD_FRAMES). Per agent i:

- publication B_i: one copy of each message (what one broadcast would carry; the
  ``tx_bytes_per_s`` of metrics.json);
- unicast per subscriber, router: the router forwards every other agent's publications
  to agent i, D_i = sum_{j != i} B_j ~ (N - 1) B; the router sends N (N - 1) B in all;
- unicast, peer mesh: agent i's own link sends one copy per subscriber, (N - 1) B_i, and
  receives D_i.

The formula column predicts B from the layouts (:func:`payload_bytes`) and the measured
number of observed targets per poses message.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse  # noqa: E402
import math  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from agents.core import STATE_PERIOD_FRAMES, AgentCore  # noqa: E402
from agents.lockstep import LockstepSwarm, Post  # noqa: E402
from estimator.metrics import rmse  # noqa: E402
from swarm_runtime.faults.links import NoLoss  # noqa: E402
from swarm_runtime.net.metering import TX_OVERHEAD_BYTES_PER_MSG, wire_bytes  # noqa: E402
from swarm_runtime.run.recorder import true_relative  # noqa: E402
from swarm_runtime.scenario import Scenario, scenario_from_dict  # noqa: E402
from swarm_runtime.wire import Message, PosesMsg, WireEncoding, decode, encode, keys  # noqa: E402
from swarm_runtime.wire.keys import Topic  # noqa: E402
from swarm_runtime.world import World  # noqa: E402
from swarm_runtime.world.feed import sensor_messages, truth_message  # noqa: E402

RUN_ID = "c0ffee"  # a networked run id has 6 hex digits
TOPICS = (Topic.PVO, Topic.POSES, Topic.STATE)
TARGET_BYTES_PER_S = 2000.0  # issue 7, target 4: publication per agent at 16 drones


def scenario(n: int, frames: int) -> Scenario:
    """The forest of benchmarks/frame.py, ``n`` drones, ``frames`` frames at 10 Hz."""
    return scenario_from_dict(
        {
            "name": f"bench-{n}",
            "seed": 11,
            "duration_s": frames / 10.0,
            "world": {"area_m": [70, 30, 3], "forest": {"count": 300, "clearance_m": 0.4}},
            "formation": {"drones": n, "radius_m": 3.0 + 0.25 * n, "spin_rad_s": 0.02},
            "sensors": {"camera": {"slots": max(8, n + 4)}},
        }
    )


@dataclass
class Run:
    """What one benchmark run measured (N drones, receivers decoding ``decoded``)."""

    n: int
    rate_hz: float
    decoded: WireEncoding
    # (encoding, topic) -> wire bytes of every published message [B]
    sizes: dict[tuple[WireEncoding, str], list[int]] = field(default_factory=dict)
    per_agent: dict[WireEncoding, np.ndarray] = field(default_factory=dict)  # (N,) B [B]
    observed: list[int] = field(default_factory=list)  # observed targets per poses message
    errors: list[np.ndarray] = field(default_factory=list)  # RPE rows [m]

    def topic_rate(self, enc: WireEncoding, topic: str) -> float:
        """Steady-state bytes per second per agent on ``topic`` [B/s]."""
        per_s = self.rate_hz / (STATE_PERIOD_FRAMES if topic == Topic.STATE else 1)
        return float(np.mean(self.sizes[(enc, topic)])) * per_s

    def publication(self, enc: WireEncoding) -> float:
        """Mean B over agents [B/s]."""
        return sum(self.topic_rate(enc, t) for t in TOPICS)

    def router_per_subscriber(self, enc: WireEncoding) -> float:
        """Mean over agents of D_i = sum_{j != i} B_j [B/s]."""
        b = self.per_agent[enc]
        return float(np.mean(b.sum() - b))

    def peer_uplink(self, enc: WireEncoding) -> float:
        """Mean over agents of (N - 1) B_i [B/s]."""
        return float((self.n - 1) * np.mean(self.per_agent[enc]))


def _sizing(run: Run, frame_counts: np.ndarray) -> Post:
    """The post of a run: every published agent message sized in every encoding (the
    per-frame topics also summed per drone); the receivers get it decoded from
    ``run.decoded``. Sensors pass as they are."""

    def post(key: str, msg: Message) -> tuple[int, Message]:
        topic = keys.topic_of(key)
        if topic is None or not topic.load:
            return 0, msg
        drone = keys.drone_of(key)
        for enc in WireEncoding:
            nbytes = wire_bytes(key, len(encode(msg, enc)))
            run.sizes.setdefault((enc, topic), []).append(nbytes)
            if topic != Topic.STATE:
                frame_counts[list(WireEncoding).index(enc), drone] += nbytes
        if isinstance(msg, PosesMsg):
            run.observed.append(int(np.count_nonzero(msg.observed)))
        payload = encode(msg, run.decoded)
        return len(payload), decode(payload)

    return post


def run(n: int, frames: int, decoded: WireEncoding) -> Run:
    """Fly ``frames`` frames of :func:`scenario` with ``n`` drones."""
    sc = scenario(n, frames)
    out = Run(n, sc.rate_hz, decoded)
    totals = np.zeros((len(WireEncoding), n))  # per-frame topics, summed over the run [B]
    cores = [AgentCore(sc, i, loss=NoLoss()) for i in range(n)]
    swarm = LockstepSwarm(cores, RUN_ID, _sizing(out, totals))
    for wf in World(sc).frames():
        rel = true_relative(truth_message(wf).poses_w)
        for c, f in zip(cores, swarm.frame(sensor_messages(wf)), strict=True):
            est = f.output.estimate.t_i_j
            others = np.arange(n) != c.drone
            out.errors.append(np.linalg.norm(est[others] - rel[c.drone, others], axis=1))
    for k, enc in enumerate(WireEncoding):
        state = out.topic_rate(enc, Topic.STATE)
        out.per_agent[enc] = totals[k] / (frames / sc.rate_hz) + state
    return out


def _uint_width(bits: int) -> int:
    """msgpack bytes of an unsigned int of ``bits`` bits."""
    return 1 if bits <= 7 else 2 if bits <= 8 else 3 if bits <= 16 else 5 if bits <= 32 else 9


def _bin(nbytes: int) -> int:
    return nbytes + (2 if nbytes <= 255 else 3)


def payload_bytes(n: int, observed: float, enc: WireEncoding, frame_width: int) -> dict[str, float]:
    """The layouts' payload bytes per message: {topic: bytes} for N drones.

    observed: mean observed targets per poses message; frame_width: msgpack bytes of the
    frame number (1 below frame 128, 2 below 256, 3 below 65536).
    """
    k, m = n - 1, observed
    head = 4 + frame_width  # array, version, kind, drone, frame
    if enc is WireEncoding.COMPACT:
        mask = _uint_width(n)
        return {
            Topic.PVO: head + _bin(12),
            Topic.POSES: head + mask + _uint_width(k) + 1 + 6 + 4.5 * m + m + 1.5 * k,
            Topic.STATE: head + mask + 1 + _bin(2 * k) + _bin(math.ceil(4.5 * k)) + _bin(k),
        }
    d = 4 if enc is WireEncoding.FLOAT32 else 8
    ids = (1 if k <= 15 else 3) + k
    return {
        Topic.PVO: head + _bin(6 * d),
        Topic.POSES: head + ids + 2 * _bin(k * d) + _bin(3 * k * d) + _bin((k + 7) // 8) + 1,
        Topic.STATE: head + ids + 2 * _bin(3 * k * d) + _bin(k * d),
    }


def predicted(r: Run, enc: WireEncoding, frame_width: int = 1) -> float:
    """The formula: B [B/s] = sum over topics of rate x (payload + TX overhead); the key
    is declared once, not sent with each put."""
    sizes = payload_bytes(r.n, float(np.mean(r.observed)), enc, frame_width)
    out = 0.0
    for topic, payload in sizes.items():
        per_s = r.rate_hz / (STATE_PERIOD_FRAMES if topic == Topic.STATE else 1)
        out += per_s * (payload + TX_OVERHEAD_BYTES_PER_MSG)
    return out


def plot(runs: list[Run], path: Path) -> None:
    """Publication (left) and router unicast per subscriber (right) against N, one line
    per encoding, the formula as crosses (PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    pub_ax, uni_ax = fig.subplots(1, 2)
    ns = [r.n for r in runs]
    for enc, colour in zip(WireEncoding, ("C0", "C1", "C2"), strict=True):
        pub_ax.plot(ns, [r.publication(enc) for r in runs], "o-", color=colour, label=enc.value)
        pub_ax.plot(ns, [predicted(r, enc) for r in runs], "x", color="k", ms=8)
        uni_ax.plot(
            ns, [r.router_per_subscriber(enc) for r in runs], "s-", color=colour, label=enc.value
        )
    pub_ax.axhline(TARGET_BYTES_PER_S, color="r", lw=0.8, ls="--", label="2.0 kB/s (16 drones)")
    pub_ax.set(title="publication per agent (one copy; x: formula)", ylim=(0, None))
    uni_ax.set(title="unicast per subscriber = (N - 1) x publication", yscale="log")
    for ax in (pub_ax, uni_ax):
        ax.set(xlabel="drones N", ylabel="B/s per agent, 10 Hz", xticks=ns)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="4 and 8 drones, 10 frames (CI)")
    p.add_argument("--plot", type=Path, default=Path("runs/bench/comm.png"))
    args = p.parse_args()
    sizes = (4, 8) if args.quick else (4, 8, 16, 32)
    runs: list[Run] = []
    rpe: dict[int, dict[WireEncoding, float]] = {}
    for n in sizes:
        frames = 10 if args.quick else (20 if n >= 32 else 40)
        r = run(n, frames, WireEncoding.COMPACT)
        runs.append(r)
        rpe[n] = {WireEncoding.COMPACT: rmse(np.concatenate(r.errors))}
        if n <= 16:
            for enc in (WireEncoding.FLOAT32, WireEncoding.FLOAT64):
                rpe[n][enc] = rmse(np.concatenate(run(n, frames, enc).errors))
    print(
        f"{'drones':>6} {'encoding':>8} {'pvo':>6} {'poses':>6} {'state':>6} {'pub B/s':>8}"
        f" {'formula':>8} {'router/sub':>10} {'peer up':>8} {'observed':>8}"
    )
    for r in runs:
        for enc in WireEncoding:
            topic = [r.topic_rate(enc, t) for t in TOPICS]
            print(
                f"{r.n:>6} {enc.value:>8} {topic[0]:>6.0f} {topic[1]:>6.0f} {topic[2]:>6.0f}"
                f" {r.publication(enc):>8.0f} {predicted(r, enc):>8.0f}"
                f" {r.router_per_subscriber(enc):>10.0f} {r.peer_uplink(enc):>8.0f}"
                f" {np.mean(r.observed):>8.2f}"
            )
    print(f"\n{'drones':>6} {'rpe compact':>11} {'float32':>8} {'float64':>8} {'ratio':>6}")
    for n, v in rpe.items():
        f32, f64 = v.get(WireEncoding.FLOAT32, math.nan), v.get(WireEncoding.FLOAT64, math.nan)
        c = v[WireEncoding.COMPACT]
        print(f"{n:>6} {c:>11.4f} {f32:>8.4f} {f64:>8.4f} {c / f64:>6.3f}")
    plot(runs, args.plot)
    print(f"\nplot: {args.plot}")


if __name__ == "__main__":
    main()
