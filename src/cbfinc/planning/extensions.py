"""How a tree planner's extensions ended: the counts behind the failure analysis.

Every extension attempt ends in exactly one of :data:`END_CAUSES` (:func:`end_cause`):

* ``reached`` - the edge ends at (within the steer's tolerance of) its target;
* ``horizon`` - it used its whole length (all roll-out segments, or the straight-line range)
  without reaching the target: the normal end of an extension toward a far sample;
* ``stalled`` - the roll-out kept moving without getting closer (the steer's stall test);
* ``stuck`` - the roll-out stopped moving (a filter holding the arm against an obstacle), or
  kept no motion at all without a collision (a filter that vetoed the first command);
* ``collided`` - the motion was cut by a collision or a joint limit after some safe motion;
* ``blocked`` - no motion was kept because the first step (or the whole straight segment) was
  rejected.

:class:`ExtensionStats` counts the attempts and the simulation steps kept per cause, and how many
attempts grew from the root. The costs a stall test or a fallback should cut are the steps spent
in ``stalled`` / ``stuck`` / ``collided`` extensions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cbfinc.planning.steer import Edge

#: The ways an extension can end (see the module docstring), in report order.
END_CAUSES = ("reached", "horizon", "stalled", "stuck", "collided", "blocked")
#: The causes of a *failed* extension: it ended early without reaching its target.
FAILED_CAUSES = ("stalled", "stuck", "collided", "blocked")


def end_cause(edge: Edge) -> str:
    """The one of :data:`END_CAUSES` that ended ``edge``."""
    if edge.reached:
        return "reached"
    if edge.collided:
        return "collided" if edge.moved else "blocked"
    if edge.stuck or not edge.moved:
        return "stuck"
    if edge.stalled:
        return "stalled"
    return "horizon"


@dataclass
class ExtensionStats:
    """Per-cause counts of one planning query's extension attempts.

    Attributes:
        counts: attempts per cause (every cause of :data:`END_CAUSES` present).
        steps: simulation steps kept per cause (0 for straight-line edges, which are not
            simulated).
        from_root: attempts whose nearest tree node was the root.
    """

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(END_CAUSES, 0))
    steps: dict[str, int] = field(default_factory=lambda: dict.fromkeys(END_CAUSES, 0))
    from_root: int = 0

    def record(self, edge: Edge, from_root: bool) -> str:
        """Count ``edge`` (grown from the root when ``from_root``); return its cause."""
        cause = end_cause(edge)
        self.counts[cause] += 1
        self.steps[cause] += int(edge.steps)
        self.from_root += int(bool(from_root))
        return cause

    @property
    def attempts(self) -> int:
        """All extension attempts counted."""
        return sum(self.counts.values())

    @property
    def failed(self) -> int:
        """Attempts that ended early without reaching their target (:data:`FAILED_CAUSES`)."""
        return sum(self.counts[c] for c in FAILED_CAUSES)

    @property
    def failed_steps(self) -> int:
        """Simulation steps kept by the failed attempts."""
        return sum(self.steps[c] for c in FAILED_CAUSES)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``{"counts": {cause: n}, "steps": {cause: n}, "from_root": n}``."""
        return {"counts": dict(self.counts), "steps": dict(self.steps),
                "from_root": int(self.from_root)}
