"""``cbfinc docs tables [--check]``: rebuild the generated tables of the docs from their rows."""

from __future__ import annotations

import argparse
from pathlib import Path

from cbfinc.cli._args import EXIT_OK, _path_arg
from cbfinc.errors import InvalidInputError

#: ``--check``'s exit status when a table differs from its rows (like "not solved": the
#: command ran, its check failed).
EXIT_DRIFT = 1


def register(sub) -> None:
    """Register ``docs`` and its ``tables`` subcommand on the top-level subparsers."""
    d = sub.add_parser("docs", help="the docs' generated tables (rebuilt from the shipped rows)")
    dsub = d.add_subparsers(dest="docs_command", metavar="SUBCOMMAND")
    dsub.required = True
    t = dsub.add_parser("tables", help="rewrite every generated table of README.md and docs/ "
                        "from its rows (--check: only report the ones that differ)")
    t.add_argument("--check", action="store_true",
                   help="change nothing; exit status 1 and one line per file whose tables "
                        "differ from their rows")
    t.add_argument("--root", default=".", type=_path_arg,
                   help="the repository root (default: the current folder)")
    t.set_defaults(func=_cmd_docs_tables)


def _cmd_docs_tables(args: argparse.Namespace) -> int:
    from cbfinc.experiments.doc_tables import check_docs, update_docs

    root = Path(args.root)
    if not (root / "docs").is_dir():
        raise InvalidInputError(f"--root: {root} has no docs/ folder (run from the repository "
                                "root, or name it)")
    if args.check:
        drift = check_docs(root, args.cbfinc_parser)
        for line in drift:
            print(f"cbfinc: {line}")
        if drift:
            print("cbfinc: run 'cbfinc docs tables' to rebuild them")
            return EXIT_DRIFT
        print("every generated table equals its rows")
        return EXIT_OK
    changed = update_docs(root, args.cbfinc_parser)
    print(f"rebuilt the generated tables; changed: "
          f"{', '.join(str(p) for p in changed) or 'nothing'}")
    return EXIT_OK
