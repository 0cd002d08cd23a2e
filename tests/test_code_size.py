"""Size limits of the source: no module over 500 lines, no function over 80 outside the kernels.

Measured with :mod:`ast` (nothing is imported): a module's length is its number of lines; a
function's (or method's, nested ones included) is ``end_lineno - lineno + 1`` of its ``def``,
docstring and body included, decorators not. A compiled kernel is a function decorated by numba
(``@njit(...)``, ``@jit(...)``, or the modules' ``@_jit`` wrapper): its loops are written out
for numba, which compiles one function at a time, and splitting them would cost calls inside
the hot loop. ``python tests/test_code_size.py`` prints every module and function over its limit.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "cbfinc"

MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

#: Modules allowed over the limit for now: path under ``src/cbfinc`` -> why. Each entry must
#: still be over the limit (a stale entry fails the test, so the list only shrinks).
KNOWN_LONG_MODULES: dict[str, str] = {}


def _is_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Whether the function is compiled by numba (a decorator named ``*jit``, called or not)."""
    for dec in node.decorator_list:
        target = dec.func if isinstance(dec, ast.Call) else dec
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name.endswith("jit"):
            return True
    return False


def sizes(root: Path = SRC) -> tuple[dict[str, int], dict[str, int]]:
    """(module path -> lines, ``path:function`` -> lines) of every module over
    :data:`MAX_MODULE_LINES` and every non-kernel function over :data:`MAX_FUNCTION_LINES`."""
    modules: dict[str, int] = {}
    functions: dict[str, int] = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        text = path.read_text(encoding="utf-8")
        n_lines = len(text.splitlines())
        if n_lines > MAX_MODULE_LINES:
            modules[rel] = n_lines
        for node in ast.walk(ast.parse(text, str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and not _is_kernel(node):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    functions[f"{rel}:{node.name}"] = length
    return modules, functions


def test_no_function_outside_the_kernels_is_over_80_lines() -> None:
    _, functions = sizes()
    assert not functions, f"functions over {MAX_FUNCTION_LINES} lines: {functions}"


def test_no_module_is_over_500_lines_but_the_known_ones() -> None:
    modules, _ = sizes()
    new = {m: n for m, n in modules.items() if m not in KNOWN_LONG_MODULES}
    assert not new, f"modules over {MAX_MODULE_LINES} lines: {new}"
    stale = sorted(set(KNOWN_LONG_MODULES) - set(modules))
    assert not stale, f"no longer over {MAX_MODULE_LINES} lines (delete from the list): {stale}"


def test_the_counter_sees_a_long_function_and_exempts_only_kernels(tmp_path) -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "a.py").write_text(
        f"def plain():\n{body}\n\n@_jit\ndef k1():\n{body}\n\n@njit(cache=True)\ndef k2():\n"
        f"{body}\n\n@numba.njit\ndef k3():\n{body}\n\nclass C:\n    @cache\n    def m(self):\n"
        + body.replace("    ", "        "))
    modules, functions = sizes(tmp_path)
    assert functions == {"a.py:plain": MAX_FUNCTION_LINES + 1,
                         "a.py:m": MAX_FUNCTION_LINES + 1}
    assert modules == {}
    (tmp_path / "b.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1))
    assert sizes(tmp_path)[0] == {"b.py": MAX_MODULE_LINES + 1}


if __name__ == "__main__":
    long_modules, long_functions = sizes()
    print(f"modules > {MAX_MODULE_LINES} lines: {len(long_modules)}")
    for name, n in sorted(long_modules.items(), key=lambda kv: -kv[1]):
        print(f"   {n} {name}{'  (known)' if name in KNOWN_LONG_MODULES else ''}")
    print(f"functions > {MAX_FUNCTION_LINES} lines outside compiled kernels: "
          f"{len(long_functions)}")
    for name, n in sorted(long_functions.items(), key=lambda kv: -kv[1]):
        print(f"   {n} {name}")
