"""cbfinc: fast, safe motion planning for robot arms with a learned CBF steer (CBF-INC-RRT)."""

__version__ = "0.1.0"
