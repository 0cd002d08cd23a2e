"""Generated references of docs/guide.md: the library's public names and the CLI's commands.

Both are tables of :mod:`.doc_tables` (``cbfinc docs tables`` rewrites them, its ``--check``
fails when a public name or a command changed without the guide), made from the code itself:
the ``__all__`` of :mod:`cbfinc` and of its main subpackages with each name's first docstring
line, and the subcommands of :func:`cbfinc.cli.build_parser` (handed in) with their help.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
from pathlib import Path

#: The packages of the reference, in the order a reader meets them.
API_PACKAGES = ("cbfinc", "cbfinc.robots", "cbfinc.scene", "cbfinc.geometry",
                "cbfinc.planning", "cbfinc.methods", "cbfinc.control", "cbfinc.cbf",
                "cbfinc.errors")


def _first_line(obj) -> str:
    """The first paragraph of ``obj``'s docstring, on one line ("–" without one)."""
    doc = (inspect.getdoc(obj) or "").strip()
    line = " ".join(doc.split("\n\n")[0].split()) if doc else "–"
    return line.replace("|", "\\|")


def _kind(obj) -> str:
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if inspect.isfunction(obj) or inspect.isbuiltin(obj):
        return "function"
    if inspect.ismodule(obj):
        return "module"
    return f"constant ({type(obj).__name__})"


def _public_names(module) -> list[str]:
    """``__all__``, or (a module without it) the public classes and functions it defines."""
    names = getattr(module, "__all__", None)
    if names is not None:
        return list(names)
    return [n for n, v in vars(module).items() if not n.startswith("_")
            and (inspect.isclass(v) or inspect.isfunction(v))
            and getattr(v, "__module__", None) == module.__name__]


def api_reference(root: Path) -> str:
    """One table per package: each public name, its kind and its docstring's first line (a
    constant has no docstring of its own: its kind says what it is)."""
    out = []
    for name in API_PACKAGES:
        module = importlib.import_module(name)
        out += [f"#### `{name}`", "", _first_line(module), "",
                "| name | kind | summary |", "|---|---|---|"]
        for attr in _public_names(module):
            obj = getattr(module, attr)
            summary = "–" if _kind(obj).startswith("constant") else _first_line(obj)
            out.append(f"| `{attr}` | {_kind(obj)} | {summary} |")
        out.append("")
    return "\n".join(out).rstrip("\n")


def _commands(parser: argparse.ArgumentParser, prefix: str):
    """(command path, help) of every subcommand under ``parser``, depth first."""
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        helps = {a.dest: a.help for a in action._choices_actions}
        for name, sub in action.choices.items():
            path = f"{prefix} {name}"
            yield path, helps.get(name) or "–"
            yield from _commands(sub, path)


def cli_reference(root: Path, parser: argparse.ArgumentParser) -> str:
    """The table of every ``cbfinc`` command and subcommand of ``parser`` (the CLI's
    :func:`cbfinc.cli.build_parser`, handed in by the caller: the CLI sits above this module)
    with its one-line help."""
    lines = ["| command | what it does |", "|---|---|"]
    for path, text in _commands(parser, "cbfinc"):
        lines.append(f"| `{path}` | {' '.join(str(text).split()).replace('|', '/')} |")
    return "\n".join(lines)
