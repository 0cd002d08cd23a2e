"""``cbfinc bench``: the paper's benchmarks and their reports, one module each
(:mod:`.bench_table1`, :mod:`.bench_arena`, :mod:`.bench_slices`, :mod:`.bench_controller`,
:mod:`.bench_combine`, :mod:`.bench_fig6`)."""

from __future__ import annotations

import argparse

from cbfinc.cli import (
    bench_arena,
    bench_combine,
    bench_controller,
    bench_fig6,
    bench_mbm,
    bench_slices,
    bench_table1,
)

#: The benchmarks in the order ``cbfinc bench --help`` lists them; each ``register(bsub)`` adds
#: its parser to the bench subparsers and sets its handler.
BENCHMARKS = (bench_table1, bench_arena, bench_slices, bench_controller, bench_combine,
              bench_fig6, bench_mbm)


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``bench`` and its benchmarks on the command subparsers ``sub``."""
    be = sub.add_parser("bench", help="benchmarks of the paper (Table I, Fig. 5 left slices, "
                                      "Fig. 6 controllers)")
    bsub = be.add_subparsers(dest="bench_command", metavar="BENCH")
    bsub.required = True
    for module in BENCHMARKS:
        module.register(bsub)
