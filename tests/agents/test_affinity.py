"""CPU pinning of an agent process (``--cpu``, set by ``swarm run``'s launcher)."""

from __future__ import annotations

import os
import subprocess
import sys

from agents.agent import pin_to_cpu
from swarm_runtime.run.supervisor import agent_cpu, pin_agents


def test_agents_go_round_robin_over_the_allowed_cpus() -> None:
    assert [agent_cpu(i, {4, 1, 7}) for i in range(7)] == [1, 4, 7, 1, 4, 7, 1]
    assert agent_cpu(5) in os.sched_getaffinity(0)


def test_auto_pins_up_to_8_agents_per_cpu() -> None:
    assert pin_agents("auto", 16, {0, 1}) and not pin_agents("auto", 17, {0, 1})
    assert pin_agents("always", 64, {0}) and not pin_agents("never", 1, {0, 1})


def test_a_cpu_the_process_may_not_use_is_refused_and_nothing_changes() -> None:
    before = os.sched_getaffinity(0)
    assert not pin_to_cpu(10**6)
    assert os.sched_getaffinity(0) == before


def test_threads_started_after_pinning_inherit_it() -> None:
    cpu = max(os.sched_getaffinity(0))
    code = (
        "import os, threading\n"
        "from agents.agent import pin_to_cpu\n"
        f"assert pin_to_cpu({cpu})\n"
        "seen = []\n"
        "t = threading.Thread(target=lambda: seen.append(os.sched_getaffinity(0)))\n"
        "t.start(); t.join()\n"
        f"assert seen == [{{{cpu}}}], seen\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
