"""Room sizes of ``ects_cli`` (issue 22): no module over 500 lines; outside compiled
(``@njit``) kernels, no function over 80 lines, and none with more than 8 parameters
outside the click commands (``self`` / ``cls`` not counted). A kernel takes its arrays
one by one (numba compiles no dataclass), so it is measured by neither rule."""

from __future__ import annotations

import ast

from conftest import REPO

MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80
MAX_PARAMETERS = 8


def _modules():
    for path in sorted((REPO / "ects_cli").rglob("*.py")):
        src = path.read_text()
        yield path.relative_to(REPO).as_posix(), src, ast.parse(src)


def _functions(tree):
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def _compiled(fn) -> bool:
    return any("jit" in ast.unparse(d) for d in fn.decorator_list)


def _parameters(fn) -> int:
    a = fn.args
    k = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
    return k - (1 if a.args and a.args[0].arg in ("self", "cls") else 0)


def test_no_module_over_500_lines():
    big = [f"{name}: {src.count(chr(10))}" for name, src, _ in _modules()
           if src.count("\n") > MAX_MODULE_LINES]
    assert not big, big


def test_no_function_over_80_lines_outside_kernels():
    long = [f"{name}:{fn.lineno} {fn.name}: {fn.end_lineno - fn.lineno + 1}"
            for name, _, tree in _modules() for fn in _functions(tree)
            if not _compiled(fn) and fn.end_lineno - fn.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, long


def test_no_function_over_8_parameters_outside_commands():
    wide = [f"{name}:{fn.lineno} {fn.name}: {_parameters(fn)}"
            for name, _, tree in _modules() if "/commands/" not in name
            for fn in _functions(tree) if not _compiled(fn) and _parameters(fn) > MAX_PARAMETERS]
    assert not wide, wide


def test_the_measure_sees_a_long_function(tmp_path):
    """The measure itself: a 90-line function with 9 parameters is caught, a kernel not."""
    body = "\n".join(f"    x{i} = {i}" for i in range(88))
    src = (f"def wide(a, b, c, d, e, f, g, h, i):\n{body}\n    return 0\n\n"
           f"@nb.njit(cache=True)\ndef kernel(a):\n{body}\n    return 0\n")
    fns = {fn.name: fn for fn in _functions(ast.parse(src))}
    assert fns["wide"].end_lineno - fns["wide"].lineno + 1 > MAX_FUNCTION_LINES
    assert _parameters(fns["wide"]) == 9 and not _compiled(fns["wide"])
    assert _compiled(fns["kernel"])
