"""``bitstar``: the BIT* expert (OMPL), for reference; it plans in static scenes only and has
no exploration count (a Table I row needs one)."""

from __future__ import annotations

from cbfinc.errors import InvalidInputError
from cbfinc.methods.method import Method


def _solve(robot, world, start, goal, seed, time_limit):
    from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar

    if not world.scene.is_static:
        raise InvalidInputError(
            "method: 'bitstar' plans in a static scene only, got a scene with moving boxes "
            "(use rrt, rrt-line or scbf-rrt)"
        )
    extra = {} if time_limit is None else {"time_limit": time_limit}  # else its 10 s limit
    return solve_bitstar(robot, world, start, goal, BitStarSettings(seed=seed, **extra))


BITSTAR = Method(name="bitstar", label="BIT*", kind="expert",
                 summary="the BIT* expert (OMPL), static scenes", solve=_solve)
