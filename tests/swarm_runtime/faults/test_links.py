from __future__ import annotations

import numpy as np

from swarm_runtime.faults.links import GilbertElliott, LossModel
from swarm_runtime.scenario import BurstLoss, scenario_from_dict


def _model(faults: dict) -> LossModel:
    return LossModel(scenario_from_dict({"formation": {"drones": 8}, "faults": faults}))


def test_partition_cuts_only_across_groups_and_only_in_its_window() -> None:
    m = _model({"partitions": [{"start_s": 1.0, "end_s": 2.0, "groups": [[0, 1], [2, 3]]}]})
    assert m.dropped(0, 2, "pvo", 15) and m.dropped(3, 1, "poses", 10)
    assert not m.dropped(0, 1, "pvo", 15)  # same group
    assert not m.dropped(0, 2, "pvo", 25)  # after the window
    assert not m.dropped(0, 5, "pvo", 15)  # drone 5 is in no group: not cut


def test_link_and_topic_overrides_take_precedence() -> None:
    m = _model(
        {
            "packet_loss": 0.0,
            "topic_loss": {"poses": 1.0},
            "link_loss": [{"src": 1, "dst": 2, "packet_loss": 1.0, "topic": "pvo"}],
        }
    )
    assert m.dropped(1, 2, "pvo", 0) and not m.dropped(2, 1, "pvo", 0)
    assert all(m.dropped(0, 3, "poses", f) for f in range(20))
    assert m.probability(1, 2, "poses") == 1.0 and m.probability(4, 5, "pvo") == 0.0


def test_gilbert_elliott_is_bursty_reproducible_and_order_free() -> None:
    cfg = BurstLoss(p_good_to_bad=0.05, p_bad_to_good=0.2, loss_good=0.0, loss_bad=1.0)
    a, b = GilbertElliott(4, cfg), GilbertElliott(4, cfg)
    forward = [a.dropped(0, 1, "pvo", f) for f in range(20000)]
    backward = [b.dropped(0, 1, "pvo", f) for f in reversed(range(20000))][::-1]
    assert forward == backward
    loss = np.mean(forward)
    assert abs(loss - 0.05 / 0.25) < 0.03  # stationary share of the bad state: 0.2
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, np.array(forward, int), 0])))[::2]
    assert runs.mean() > 3.0  # losses come in bursts (mean bad sojourn 1 / 0.2 = 5)
