"""cbfinc: fast, safe motion planning for robot arms with a learned CBF steer (CBF-INC-RRT).

``cbfinc.plan(robot, scene, start, goal, method=...)`` plans one problem
(:func:`cbfinc.methods.plan`); the methods are listed in :data:`cbfinc.methods.METHODS`.
"""

__version__ = "0.1.0"
__all__ = ["plan"]


def __getattr__(name: str):
    # `plan` is loaded on first use: importing cbfinc (e.g. for the CLI's --help) stays cheap
    if name == "plan":
        from cbfinc.methods.planner import plan

        return plan
    raise AttributeError(f"module 'cbfinc' has no attribute {name!r}")
