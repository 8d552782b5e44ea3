"""The wire's messages and codec under the module name they had before the wire became a
package (kept for code written against it; new code imports :mod:`swarm_runtime.wire`)."""

from swarm_runtime.wire import *  # noqa: F403
from swarm_runtime.wire import __all__  # noqa: F401
