"""hgs_runtime: real-time shared-control runtime for haptic guidance steering."""

__version__ = "0.1.0"

# first: decides whether the mypyc-compiled hot modules or their .py sources are imported
from . import _accel  # noqa: E402,F401
