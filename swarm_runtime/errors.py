"""One root exception for the runtime, one subclass per area.

Only the process boundary (``swarm_runtime.cli``) catches these and exits non-zero;
messages say what is wrong, where, and what to do.
"""


class SwarmError(Exception):
    """Root of every error this package raises on purpose."""


class ScenarioError(SwarmError):
    """A scenario file or override is wrong (exit status 2)."""


class MessageError(SwarmError):
    """A received payload is malformed; it is dropped and counted."""


class LaunchError(SwarmError):
    """A swarm could not be started or did not finish."""


class ReportError(SwarmError):
    """A run directory cannot be turned into a report (a file is missing or unreadable)."""


class SecurityError(SwarmError):
    """Certificates or TLS / access-control settings are missing or wrong (exit status 2)."""


class DatasetError(SwarmError):
    """A dataset to import is missing a file, or a file is empty, lacks a column, holds a
    value that is not a number, or its clock runs backwards or stops (exit status 2)."""
