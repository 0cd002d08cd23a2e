"""The package's layers only call down: no import cycles between modules, no upward imports.

The import graph is read from the source with :mod:`ast` (nothing is imported). One node per
module of ``src/cbfinc`` (a package's ``__init__.py`` is the node named by the package). An edge
``a -> b`` is every import statement of ``a`` that names a ``cbfinc`` module ``b``, wherever the
statement stands: at module level, inside a function (the lazy imports that keep start-up
cheap), under ``if TYPE_CHECKING:`` or in a ``try``. ``import cbfinc.x.y`` and
``from cbfinc.x import y`` with ``y`` a module give an edge to ``cbfinc.x.y``; ``from cbfinc.x
import name`` with ``name`` not a module gives an edge to the package ``cbfinc.x`` itself;
relative imports are resolved against the importing module's package.

Not counted: the parents that Python imports on the way (``import cbfinc.a.b`` also runs
``cbfinc/__init__.py`` and ``cbfinc/a/__init__.py``: counting them would make every package that
re-exports its modules a cycle), and imports by a computed name (``importlib.import_module``;
the one such use, ``cbfinc.cbf``'s lazy attributes, names the same modules under
``TYPE_CHECKING``, so its edges are counted there).

:data:`LAYERS` is the layer table, lowest first (the architecture in docs/architecture.md): a module
may import modules of its own layer or of a lower one, never of a higher one; modules of one
layer may import each other as long as no cycle forms.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "cbfinc"

#: The layers, lowest first: the top-level names under ``cbfinc`` (sub-packages and the
#: modules directly in ``cbfinc/``; ``""`` is ``cbfinc/__init__.py``, the ``cbfinc.plan``
#: facade over :mod:`cbfinc.methods`).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "_lazy"),             # the project's exception types; lazy package names
    ("_checks", "files", "strict_json", "npz_schema", "_numba", "compiled"),  # argument
                                     # checks, atomic file writes, the strict JSON decoder, the
                                     # .npz array tables, the numba switch, the compiled parts'
                                     # spec types
    ("infra",),                      # run infrastructure: executor, locks, resumable rows
    ("robots",),                     # kinematics and collision bodies
    ("scene",),                      # boxes, scenes, generators, the scene format
    ("geometry",),                   # CollisionWorld, motion validators, observations
    ("control",),                    # roll-out, LQR, the CBF condition, QP, filters
    ("cbf",),                        # data collection, networks, training, NumPy inference
    ("planning",),                   # steers, RRT, RRT-Connect, BIT*, trajectories, problems
    ("rl", "imitation"),             # the learned baselines (DDPG actors, imitation policies)
    ("methods", "", "warmup", "warm_stamp"),  # the method registry, plan(), the cbfinc.plan
                                     # facade, the warm-up that compiles the kernels through
                                     # plan() and its stamp of numba's cache
    ("view",),                       # recordings, the replay page, the viewer
    ("experiments",),                # problem sets, Table I, the arena, the controller bench
    ("cli",),                        # `cbfinc ...`
)

#: The only ``cbfinc`` modules the compiled package (specs, kernels and their packers) may
#: import, besides its own: the numba switch and the error types. The kernels stay below every
#: part that hands them its arrays.
COMPILED_MAY_IMPORT = frozenset({"cbfinc._numba", "cbfinc.errors"})

#: Upward imports tolerated for now: (importer, imported) -> why. Empty: the layers only call
#: down. Each entry must still exist (a stale entry fails the test, so the list only shrinks).
KNOWN_UPWARD: dict[tuple[str, str], str] = {}


# ------------------------------------------------------------------ the graph
def module_names(root: Path) -> dict[str, tuple[Path, bool]]:
    """Every module under the package folder ``root``: dotted name -> (file, is a package)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts.pop()
        out[".".join(parts)] = (path, is_pkg)
    return out


def import_graph(root: Path) -> dict[str, set[str]]:
    """The import graph of the package folder ``root`` (see the module docstring):
    module -> the modules of the same package it imports (no self-edges)."""
    modules = module_names(root)
    top = root.name
    graph: dict[str, set[str]] = {}
    for name, (path, is_pkg) in modules.items():
        package = name if is_pkg else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.add(sub if sub in modules else source)
        graph[name] = {t for t in targets
                       if t != name and (t == top or t.startswith(top + ".")) and t in modules}
        unresolved = {t for t in targets
                      if (t == top or t.startswith(top + ".")) and t not in modules}
        assert not unresolved, f"{name} imports modules that do not exist: {sorted(unresolved)}"
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles: every strongly connected component of more than one module
    (Tarjan's algorithm), each sorted, the list sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def layer_of(module: str, layers: tuple[tuple[str, ...], ...] = LAYERS) -> int:
    """The index in ``layers`` of ``module``'s top-level name (``""`` for the package itself)."""
    parts = module.split(".")
    head = parts[1] if len(parts) > 1 else ""
    for i, names in enumerate(layers):
        if head in names:
            return i
    raise KeyError(f"{module}: {head!r} is in no layer of the table")


def upward_imports(graph: dict[str, set[str]],
                   layers: tuple[tuple[str, ...], ...] = LAYERS) -> list[tuple[str, str]]:
    """Every edge from a module to one of a higher layer, sorted."""
    return sorted((a, b) for a, bs in graph.items() for b in bs
                  if layer_of(b, layers) > layer_of(a, layers))


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph(SRC)


# ------------------------------------------------------------------ the package
def test_every_package_has_a_layer(graph):
    """A new sub-package (or top-level module) must be placed in the table."""
    assert len(graph) > 100 and sum(map(len, graph.values())) > 300  # the whole source was read
    for module in graph:
        layer_of(module)
    listed = [n for names in LAYERS for n in names]
    assert len(listed) == len(set(listed))
    present = {m.split(".")[1] if "." in m else "" for m in graph}
    assert not set(listed) - present, f"layers that no longer exist: {set(listed) - present}"


def test_no_import_cycles(graph):
    found = cycles(graph)
    assert not found, f"{len(found)} import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_no_upward_imports(graph):
    upward = upward_imports(graph)
    unexpected = [e for e in upward if e not in KNOWN_UPWARD]
    assert not unexpected, (f"{len(unexpected)} upward imports: "
                            + "; ".join(f"{a} -> {b}" for a, b in unexpected))
    stale = sorted(set(KNOWN_UPWARD) - set(upward))
    assert not stale, f"fixed, remove from KNOWN_UPWARD: {stale}"


def test_compiled_imports_only_the_numba_switch_and_itself(graph):
    """Kernels may import NumPy, numba, :mod:`cbfinc._numba` (and the error types) and each
    other: nothing of cbfinc that the layer table would allow beside them (argument checks,
    files) or above."""
    inside = {m for m in graph if m == "cbfinc.compiled" or m.startswith("cbfinc.compiled.")}
    assert len(inside) > 5  # the specs and the kernels were read
    outside = sorted((a, b) for a in inside for b in graph[a]
                     if b not in inside and b not in COMPILED_MAY_IMPORT)
    assert not outside, "compiled imports " + "; ".join(f"{a} -> {b}" for a, b in outside)


# ------------------------------------------------------------------ the checker itself
def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / "pkg" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


def test_graph_counts_every_kind_of_import(tmp_path):
    """Module-level, lazy, TYPE_CHECKING, relative and package imports are all edges."""
    root = _write(tmp_path, {
        "__init__.py": "",
        "low/__init__.py": "from pkg.low.a import A\n",
        "low/a.py": "A = 1\n",
        "low/b.py": "from . import a\nfrom .a import A\n",
        "mid/__init__.py": "",
        "mid/m.py": ("from typing import TYPE_CHECKING\n"
                     "import numpy\n"
                     "if TYPE_CHECKING:\n    from pkg.top import t\n"
                     "def f():\n    import pkg.low.b\n    from pkg.low import A\n"),
        "top/__init__.py": "",
        "top/t.py": "from ..mid import m\n",
    })
    graph = import_graph(root)
    assert graph["pkg.low"] == {"pkg.low.a"}
    assert graph["pkg.low.b"] == {"pkg.low.a"}
    assert graph["pkg.mid.m"] == {"pkg.top.t", "pkg.low.b", "pkg.low"}
    assert graph["pkg.top.t"] == {"pkg.mid.m"}
    assert cycles(graph) == [["pkg.mid.m", "pkg.top.t"]]
    layers = (("low",), ("mid",), ("top", ""))
    assert upward_imports(graph, layers) == [("pkg.mid.m", "pkg.top.t")]


def test_graph_refuses_an_import_of_a_missing_module(tmp_path):
    root = _write(tmp_path, {"__init__.py": "", "a.py": "from pkg.gone import x\n"})
    with pytest.raises(AssertionError, match="do not exist"):
        import_graph(root)
