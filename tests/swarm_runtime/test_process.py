import subprocess
import sys

import pytest

from swarm_runtime.process import tune_allocator

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")


def _in_fresh_process(code: str, env: dict[str, str] | None = None) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_tune_allocator_takes_on_glibc_and_numpy_still_works() -> None:
    code = (
        "import numpy as np; from swarm_runtime.process import tune_allocator\n"
        "ok = tune_allocator()\n"
        "a = [np.ones((400, 100)) @ np.ones((100, 100)) for _ in range(50)]\n"
        "print(ok, float(a[-1][0, 0]))"
    )
    assert _in_fresh_process(code) == "True 100.0"


def test_users_own_glibc_settings_win() -> None:
    import os

    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_="131072")
    code = "from swarm_runtime.process import tune_allocator; print(tune_allocator())"
    assert _in_fresh_process(code, env) == "False"


def test_tune_allocator_is_idempotent_here() -> None:
    first = tune_allocator()
    assert tune_allocator() == first
