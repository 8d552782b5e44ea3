"""What every scenario model shares: closed, frozen, finite, and the number types."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Probability = Annotated[float, Field(ge=0.0, le=1.0)]
PositiveFloat = Annotated[float, Field(gt=0.0)]
NonNegFloat = Annotated[float, Field(ge=0.0)]
DroneId = Annotated[int, Field(ge=0, le=63)]


class Model(BaseModel):
    """Base of every scenario model: unknown keys are errors, values are frozen.

    allow_inf_nan=False: every number must be finite (an infinite duration has no frame
    count); the one exception is huber_delta, where inf disables the robust loss.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
