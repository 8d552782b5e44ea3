"""What every scenario model shares: closed, frozen, finite, and the number types."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from swarm_runtime.wire.fields import MAX_SWARM_DRONES

MAX_FORMATION_DRONES = MAX_SWARM_DRONES  # the wire's drone ids bound the swarm (wire/fields.py)

Probability = Annotated[float, Field(ge=0.0, le=1.0)]
PositiveFloat = Annotated[float, Field(gt=0.0)]
NonNegFloat = Annotated[float, Field(ge=0.0)]
DroneId = Annotated[int, Field(ge=0, le=MAX_SWARM_DRONES - 1)]


class Model(BaseModel):
    """Base of every scenario model: unknown keys are errors, values are frozen.

    allow_inf_nan=False: every number must be finite (an infinite duration has no frame
    count); the one exception is huber_delta, where inf disables the robust loss.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
