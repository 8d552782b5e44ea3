"""The faults table names every fault setting once, with modules and places that exist."""

from __future__ import annotations

import importlib

from swarm_runtime.faults import FAULTS
from swarm_runtime.scenario import FaultsConfig


def _resolve(dotted: str) -> object:
    """Import the longest module prefix of ``dotted`` and walk the rest as attributes."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for name in parts[k:]:
            obj = getattr(obj, name)
        return obj
    raise ImportError(dotted)


def test_every_fault_setting_is_in_the_table_once() -> None:
    settings = [f.setting for f in FAULTS]
    assert sorted(settings) == sorted(FaultsConfig.model_fields)
    assert len(set(settings)) == len(settings)


def test_the_table_names_real_modules_and_places() -> None:
    for f in FAULTS:
        _resolve(f.module)
        for place in f.applied.split(";"):
            _resolve(place.strip())
