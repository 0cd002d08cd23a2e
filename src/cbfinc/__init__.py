"""cbfinc: fast, safe motion planning for robot arms with a learned CBF steer (CBF-INC-RRT).

``cbfinc.plan(robot, scene, start, goal, method=...)`` plans one problem
(:func:`cbfinc.methods.plan`); the methods are listed in :data:`cbfinc.methods.METHODS`.
``cbfinc.SafetyFilter(robot, barrier, settings).filter(q, u_nominal, observation, t)`` keeps
any nominal command safe with the learned barrier (:mod:`cbfinc.methods.safety_filter`).
"""

__version__ = "0.1.0"
__all__ = ["CloudObservation", "FilterRecord", "SafetyFilter", "SafetyFilterSettings", "plan"]

#: The safety filter's public names (loaded on first use, as ``plan``).
_FILTER_NAMES = ("CloudObservation", "FilterRecord", "SafetyFilter", "SafetyFilterSettings")


def __getattr__(name: str):
    # `plan` is loaded on first use: importing cbfinc (e.g. for the CLI's --help) stays cheap
    if name == "plan":
        from cbfinc.methods.planner import plan

        return plan
    if name in _FILTER_NAMES:
        from cbfinc.methods import safety_filter

        return getattr(safety_filter, name)
    raise AttributeError(f"module 'cbfinc' has no attribute {name!r}")
