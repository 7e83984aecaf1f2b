"""hgs_runtime: real-time shared-control runtime for haptic guidance steering."""

__version__ = "0.1.0"
