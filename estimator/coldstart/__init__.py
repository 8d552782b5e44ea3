"""Cold start: every neighbour's relative 4-DoF pose without a take-off plan, from UWB
ranges, anonymous bearings (the observer's and the neighbours' shared ones) and both
drones' odometry. :class:`ColdStart` is one observer's state; the modules below are its
pieces (layout: one frame; votes: the window; solver: the state machine)."""

from estimator.coldstart.solver import ColdStart, ColdStartConfig, Localized, RangeBook, SharedView

__all__ = ["ColdStart", "ColdStartConfig", "Localized", "RangeBook", "SharedView"]
