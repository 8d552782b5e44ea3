"""Public multi-robot datasets as our recordings (``swarm import``): a flight read from its
files (:mod:`.miluv`, :mod:`.tiers`: :class:`~.flight.RealFlight`), the frames the agents
replay with what it lacks synthesized (:mod:`.synthesize`), written as a
``recording.mcap`` that ``swarm replay`` runs, offline or networked, scored against the
dataset's motion capture. :mod:`.uwb` measures the real ranges' errors.
docs/datasets.md: where each dataset comes from and how to get it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from swarm_runtime.datasets.flight import RealFlight
from swarm_runtime.datasets.synthesize import Imported, ImportSettings, OdometrySource, synthesize
from swarm_runtime.errors import DatasetError
from swarm_runtime.wire import encode, keys

IMPORT_RUN_ID = "import"
DATASET_KEYS = ("dataset", "dataset_source", "synthesized", "kept")  # the recording's metadata


class DatasetFormat(StrEnum):
    """The datasets ``swarm import`` reads."""

    MILUV = "miluv"  # an experiment folder
    TIERS = "tiers"  # a ROS 2 bag folder


@dataclass(frozen=True)
class ImportResult:
    """What ``swarm import`` wrote: the recording, the flight, its frames and scenario."""

    path: Path
    flight: RealFlight
    imported: Imported


def read_flight(fmt: DatasetFormat, src: Path) -> RealFlight:
    """The flight in ``src`` (DatasetError if it is missing or malformed)."""
    if fmt is DatasetFormat.MILUV:
        from swarm_runtime.datasets.miluv import read_miluv

        return read_miluv(src)
    from swarm_runtime.datasets.tiers import read_tiers

    return read_tiers(src)


def dataset_metadata(flight: RealFlight, imported: Imported) -> dict[str, str]:
    """The recording's metadata entries of an import (JSON lists for the lists)."""
    return {
        "dataset": flight.name,
        "dataset_source": flight.source,
        "synthesized": json.dumps(list(imported.synthesized)),
        "kept": json.dumps(list(imported.kept)),
    }


def import_dataset(
    fmt: DatasetFormat, src: Path, out: Path, settings: ImportSettings
) -> ImportResult:
    """Read ``src`` in format ``fmt`` and write its frames to the recording ``out``."""
    flight = read_flight(fmt, src)
    return write_flight(flight, synthesize(flight, settings), out)


def write_flight(flight: RealFlight, imported: Imported, out: Path) -> ImportResult:
    """Write the frames of ``imported`` (of ``flight``) to the recording ``out``."""
    from swarm_runtime.run.recording import McapRecorder

    out.parent.mkdir(parents=True, exist_ok=True)
    rec = McapRecorder(
        out, imported.scenario, IMPORT_RUN_ID, "import", dataset_metadata(flight, imported)
    )
    try:
        for ff in imported.frames:
            rec.write(keys.truth(IMPORT_RUN_ID), encode(ff.truth), ff.truth)
            for msg in ff.sensors:
                rec.write(keys.sensors(IMPORT_RUN_ID, msg.drone), encode(msg), msg)
    finally:
        rec.close()
    return ImportResult(out, flight, imported)


__all__ = [
    "DatasetError",
    "DatasetFormat",
    "ImportResult",
    "ImportSettings",
    "OdometrySource",
    "dataset_metadata",
    "import_dataset",
    "read_flight",
    "write_flight",
]
