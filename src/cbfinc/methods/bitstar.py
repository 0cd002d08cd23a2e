"""The OMPL experts, for reference: ``bitstar`` (BIT*) and ``ompl-rrtc`` (OMPL's RRTConnect),
both with our validity checker; they plan in static scenes only and have no exploration count
(a Table I row needs one)."""

from __future__ import annotations

from cbfinc.errors import InvalidInputError
from cbfinc.methods.method import Method


def _static_only(name: str, world) -> None:
    if not world.scene.is_static:
        raise InvalidInputError(
            f"method: {name!r} plans in a static scene only, got a scene with moving boxes "
            "(use rrt, rrt-line or scbf-rrt)"
        )


def _solve(robot, world, start, goal, seed, time_limit):
    from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar

    _static_only("bitstar", world)
    extra = {} if time_limit is None else {"time_limit": time_limit}  # else its 10 s limit
    return solve_bitstar(robot, world, start, goal, BitStarSettings(seed=seed, **extra))


#: ``ompl-rrtc``'s validity-check budget: none in practice; its time limit ends a solve.
OMPL_RRTC_MAX_CHECKS = 10**12


def _solve_rrtc(robot, world, start, goal, seed, time_limit):
    from cbfinc.planning.bitstar import BitStarSettings, solve_rrtconnect

    _static_only("ompl-rrtc", world)
    extra = {} if time_limit is None else {"time_limit": time_limit}  # else a 10 s limit
    return solve_rrtconnect(robot, world, start, goal,
                            BitStarSettings(seed=seed, max_checks=OMPL_RRTC_MAX_CHECKS, **extra))


BITSTAR = Method(name="bitstar", label="BIT*", kind="expert",
                 summary="the BIT* expert (OMPL), static scenes", solve=_solve)
OMPL_RRTC = Method(name="ompl-rrtc", label="OMPL RRTConnect", kind="expert",
                   summary="OMPL's RRTConnect with our validity checker, static scenes",
                   solve=_solve_rrtc)
