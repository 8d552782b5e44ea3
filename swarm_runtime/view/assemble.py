"""Frames of the view from a stream of decoded messages, complete or given up on.

Live, the messages of a frame arrive in any order and some never come (a late or crashed
agent, a sample the router dropped). :class:`FrameAssembler` keeps the frames it has not
handed out yet; a frame is ready once its truth and every drone's telemetry are in, or
once the truth of a frame ``patience`` frames later arrived (then with what it has).
When the viewer falls behind, :meth:`FrameAssembler.ready` hands out only the newest
frames and counts the others as dropped: the view skips frames, it never holds a
message back from the swarm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarm_runtime.wire import Message, SensorsMsg, TelemetryMsg, TruthMsg

PATIENCE_FRAMES = 2  # a frame is drawn incomplete once the truth of frame + this is in
MAX_PENDING = 64  # frames kept waiting at most; older ones are dropped


@dataclass
class FrameParts:
    """What arrived of one frame."""

    frame: int
    truth: TruthMsg | None = None
    sensors: dict[int, SensorsMsg] = field(default_factory=dict)
    telemetry: dict[int, TelemetryMsg] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Truth and the telemetry of every drone of the truth are in."""
        return self.truth is not None and len(self.telemetry) >= self.truth.poses_w.shape[0]


class FrameAssembler:
    """Collects messages by frame; hands out frames in frame order, each once.

    patience: frames to wait for missing telemetry (see :data:`PATIENCE_FRAMES`).
    keep: at most this many frames per :meth:`ready` call; older ready ones are dropped
        (None: hand out all, as for a recording).
    max_pending: frames kept waiting at most, older ones dropped (None: no bound, as for
        a recording read whole).
    """

    def __init__(
        self,
        patience: int = PATIENCE_FRAMES,
        keep: int | None = None,
        max_pending: int | None = MAX_PENDING,
    ) -> None:
        self.patience = patience
        self.keep = keep
        self.max_pending = max_pending
        self.dropped = 0  # frames never handed out: the viewer was behind, or too old
        self._parts: dict[int, FrameParts] = {}
        self._done = -1  # every frame up to this one was handed out or dropped
        self._newest_truth = -1

    def add(self, msg: Message) -> None:
        """Take one message; other kinds than truth, sensors and telemetry are ignored."""
        if not isinstance(msg, TruthMsg | SensorsMsg | TelemetryMsg) or msg.frame <= self._done:
            return
        parts = self._parts.get(msg.frame)
        if parts is None:
            parts = self._parts[msg.frame] = FrameParts(msg.frame)
        if isinstance(msg, TruthMsg):
            parts.truth = msg
            self._newest_truth = max(self._newest_truth, msg.frame)
        elif isinstance(msg, SensorsMsg):
            parts.sensors[msg.drone] = msg
        else:
            parts.telemetry[msg.drone] = msg
        while self.max_pending is not None and len(self._parts) > self.max_pending:
            self._drop(min(self._parts))

    def ready(self, flush: bool = False) -> list[FrameParts]:
        """Frames to draw now, oldest first (``flush``: every frame that has its truth)."""
        out: list[FrameParts] = []
        for k in sorted(self._parts):
            parts = self._parts[k]
            due = parts.complete or k + self.patience <= self._newest_truth or flush
            if not due:
                break
            del self._parts[k]
            self._done = k
            if parts.truth is not None:
                out.append(parts)
            else:
                self.dropped += 1
        if self.keep is not None and len(out) > self.keep:
            self.dropped += len(out) - self.keep
            out = out[-self.keep :]
        return out

    def _drop(self, k: int) -> None:
        del self._parts[k]
        self._done = max(self._done, k)
        self.dropped += 1
