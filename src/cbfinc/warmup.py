"""Compile numba's kernels before anything is timed, and say so when it takes a while.

numba compiles a kernel on its first call in a process and keeps the machine code in its disk
cache (``cache=True``, :func:`cbfinc._numba.cached_njit`), so only the first run after an
install (or after the sources change) compiles; later runs load the cached code. Both happen
lazily, on a kernel's first call: without a warm-up, the first planner of a fresh install
counted ~35 s of compilation in its planning time (``cbfinc demo``: RRT "36.92 s" against
sCBF-INC-RRT "0.03 s"), and every later run still ~0.5 s of cache loading.

:func:`warm_up` drives the public entry points on the problem about to be planned (a plan of
the same method, robot, scene and settings on a budget of :data:`WARM_EXPLORATIONS`
explorations, then the clearance and motion checks that post-processing and the written
trajectory's clearance use), so every kernel and every argument-type specialisation the real
plan needs is compiled (or loaded) before its clock starts. It knows no kernel by name: a
kernel added to, or refactored in, the fast path is warmed as long as the planner calls it.

:class:`CompileWatch` listens to numba's own ``numba:compile`` events (fired on a compilation,
not on a cache load): the progress line is printed only when compiling starts, with its total
time at the end, and any compilation left in a timed plan (a kernel the short warm-up did not
reach) is reported apart by the summary (``compile_time_s``) instead of hidden in it.
"""

from __future__ import annotations

import contextlib
import itertools
import sys
import time
from collections.abc import Callable
from typing import IO, Any, Final, Literal

#: Explorations of the warm-up plan: enough to reach the steer's roll-out, its collision
#: and certified segment checks and the goal join. Once the kernels are loaded the whole
#: warm-up of ``cbfinc demo`` (two such plans, the checks, the read-outs) takes 0.3 s at a
#: load of 5 on 2 cores; the process's one-time costs it moves ahead of the clocks (numba's
#: cache loads, torch's import for a learned model) were paid inside the first plan before.
WARM_EXPLORATIONS = 20

#: The progress line printed when numba starts compiling (to stderr: stdout keeps the answer).
MESSAGE = "cbfinc: compiling the numba kernels (first run only; later runs load them from " \
          "numba's cache)..."


class CompileWatch:
    """Time numba spends compiling kernels, and loading them from its cache, while it is active
    (a context manager).

    Compilations are numba's ``numba:compile`` events; loading is the rest of the time numba
    holds its compiler lock (``numba:compiler_lock``: it takes it to load a cached kernel,
    or to compile one, on a kernel's first call with new argument types).

    Attributes:
        seconds: total wall time of top-level compilations so far [s] (a kernel that compiles
            the kernels it calls counts once).
        compiled: top-level compilations so far.
        locked_seconds: total wall time inside numba's compiler lock so far [s] (compiling
            and loading).
        stream: where the progress line goes when a compilation starts (None: silent).
    """

    def __init__(self, stream: IO[str] | None = None) -> None:
        self.seconds = 0.0
        self.compiled = 0
        self.locked_seconds = 0.0
        self.stream = stream
        self.announced = False
        self.started = time.perf_counter()  # set again on entering
        self._depth = {"numba:compile": 0, "numba:compiler_lock": 0}
        self._t0 = {"numba:compile": 0.0, "numba:compiler_lock": 0.0}
        self._listener: Any = None

    @property
    def load_seconds(self) -> float:
        """Time spent loading cached kernels so far [s]: in the lock, not compiling (with a
        compilation, also numba's cache look-up and save around it)."""
        return max(0.0, self.locked_seconds - self.seconds)

    def __enter__(self) -> CompileWatch:
        self.started = time.perf_counter()
        # numba not imported: nothing can compile (the NumPy kernels were chosen, or nothing
        # compiled is used), and importing it would cost ~0.2 s for nothing
        if "numba" not in sys.modules:
            return self
        from numba.core import event

        watch = self

        class _Listener(event.Listener):
            def on_start(self, ev) -> None:
                watch._started(ev.kind)

            def on_end(self, ev) -> None:
                watch._ended(ev.kind)

        self._listener = _Listener()
        for kind in self._depth:
            event.register(kind, self._listener)
        return self

    def __exit__(self, *exc) -> None:
        if self._listener is not None:
            from numba.core import event

            for kind in self._depth:
                event.unregister(kind, self._listener)
            self._listener = None

    def _started(self, kind: str) -> None:
        if self._depth[kind] == 0:
            self._t0[kind] = time.perf_counter()
            if (kind == "numba:compile" and self.stream is not None
                    and not self.announced):
                print(MESSAGE, file=self.stream, flush=True)
                self.announced = True
        self._depth[kind] += 1

    def _ended(self, kind: str) -> None:
        self._depth[kind] -= 1
        if self._depth[kind] == 0:
            dt = time.perf_counter() - self._t0[kind]
            if kind == "numba:compile":
                self.seconds += dt
                self.compiled += 1
            else:
                self.locked_seconds += dt


#: ``warm_up``'s default stream: the ``sys.stderr`` of the moment of the call (a default bound
#: at import would keep a stream that was replaced since, e.g. by a test's capture, and closed).
STDERR: Final = "stderr"
Stream = IO[str] | Literal["stderr"] | None


def warm_up(robot, scene, start, goal, methods, *, stream: Stream = STDERR,
            extra: Callable[[Any], object] | None = None, skip_when_cached: bool = False,
            watch: CompileWatch | None = None, **options) -> float:
    """Compile (or load) every numba kernel that planning ``methods`` on this problem uses.

    With ``skip_when_cached``, nothing is done when numba's cache is known to hold all of it
    already (:mod:`cbfinc.warm_stamp`: the stamp a complete warm-up of the same case left,
    and neither the sources, numba nor its cache files changed since): the kernels then load
    on their first call in the plan, which the caller measures apart
    (:attr:`CompileWatch.load_seconds`). ``cbfinc plan`` (one planner, ~0.3-1 s sooner done)
    asks for it; ``cbfinc demo`` and ``bench table1`` do not: they compare planners' times,
    which must not hold a process's one-time loading.

    Plans the problem with each method on :data:`WARM_EXPLORATIONS` explorations (an expert:
    no plan, only the checks), then runs the world's distance, clearance, collision and
    path-clearance queries and both motion validators on start and goal, on writable arrays
    and on the read-only ones a :class:`~cbfinc.planning.Trajectory` holds (numba compiles
    one specialisation per argument type), all on worlds of its own: the plans that follow
    see no trace of it (same trees, same numbers). Errors are left to the real plan (a start
    in collision fails there with its own message). Without numba it does nothing (and costs
    nothing).

    Args:
        robot, scene: the problem's :class:`~cbfinc.robots.Robot` and scene.
        start, goal: (n,) configurations [rad].
        methods: names of :data:`cbfinc.methods.METHODS`.
        stream: where the progress line goes if anything compiles (None: silent;
            :data:`STDERR`: the current ``sys.stderr``).
        extra: ``extra(world)``, whatever else the command runs untimed afterwards (e.g. the
            read-outs of a post-processed path), run last in the warm-up's world.
        skip_when_cached: do nothing when the stamp says the cache is warm.
        watch: the caller's active :class:`CompileWatch` (its progress line and its total
            are shared: e.g. the endpoint checks that compiled first); None: one of its own.
        options: the keywords of :func:`cbfinc.plan` the real plan uses (``validator``,
            ``model_path``, ``settings``, ``artefacts``...; ``max_explored`` and
            ``time_limit`` are replaced).

    Returns:
        The time spent compiling [s] (0 when everything was cached).
    """
    import cbfinc.methods.planner  # noqa: F401  (the geometry: numba, if its kernels use it)

    if "numba" not in sys.modules:  # the NumPy kernels (or numba is not installed)
        return 0.0
    from cbfinc import warm_stamp
    from cbfinc._numba import KERNELS

    key = warm_stamp.case_key(robot, scene, methods, options, extra is not None)
    # a compilation already seen (the endpoint checks) means the cache was not warm
    if (skip_when_cached and not (watch is not None and watch.compiled)
            and warm_stamp.is_fresh(key)):
        return 0.0
    if stream == STDERR:
        stream = sys.stderr
    before = 0.0 if watch is None else watch.seconds
    with contextlib.nullcontext(watch) if watch is not None else CompileWatch(stream) as w:
        _exercise(robot, scene, start, goal, methods, extra, options)
    if w.announced:
        print(f"cbfinc: kernels compiled in {w.seconds:.1f} s (warm-up "
              f"{time.perf_counter() - w.started:.1f} s in all)", file=stream, flush=True)
    warm_stamp.record(key, KERNELS)
    return w.seconds - before


def _exercise(robot, scene, start, goal, methods, extra, options: dict[str, Any]) -> None:
    """The warm-up's work (see :func:`warm_up`)."""
    import numpy as np

    from cbfinc.errors import CbfincError
    from cbfinc.geometry import CollisionWorld, path_clearance
    from cbfinc.methods import METHODS
    from cbfinc.methods.planner import make_validator, plan
    from cbfinc.planning import Trajectory

    options = {k: v for k, v in options.items() if k not in ("max_explored", "time_limit")}
    world = CollisionWorld(robot, scene)
    # errors are the real plan's to report (a start in collision, a missing model...)
    for name in methods:
        if METHODS[name].kind == "expert":
            continue  # no exploration budget; its collision checks are the world's below
        with contextlib.suppress(CbfincError):
            plan(robot, CollisionWorld(robot, scene), start, goal, method=name,
                 max_explored=WARM_EXPLORATIONS, **options)
    q = np.stack([np.asarray(start, dtype=float), np.asarray(goal, dtype=float)])
    traj = Trajectory(np.array([0.0, 1.0 / 30.0]), q)  # read-only arrays
    with contextlib.suppress(CbfincError):
        for Q in (q, traj.states):
            for x in Q:
                for t in (0.0, None):
                    world.distance(x, t)
                    world.min_distance(x, t)
                    world.clearance(x, t)
                    world.in_collision(x, t)
            path_clearance(world, Q, traj.times, tol=1e-4)
        # a tree node (writable) to a state of a read-only path, and every other mix
        for a, b in itertools.product((q[0], traj.states[0]), (q[1], traj.states[1])):
            for method in ("certified", "discrete"):
                make_validator(world, method).segment_valid(a, b)
        if extra is not None:
            extra(world)
