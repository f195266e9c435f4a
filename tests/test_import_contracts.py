"""The layer contracts of ``ects_cli`` (pyproject.toml, ``[tool.importlinter]``), checked by
import-linter: commands > tasks > solvers > problems > scene, solvers importing neither io
nor scene, problems importing no solver, report importing no task, io importing no
report, and no import cycle between the modules of any package. Imports inside functions count; an exception would
be an explicit, commented ``ignore_imports`` entry there (none is needed now). And no test
imports a script.
"""

from __future__ import annotations

import textwrap
import tomllib

from importlinter.cli import lint_imports

from conftest import REPO


def _lint(config, capsys) -> tuple[int, str]:
    """import-linter's exit code and its report for the contracts of ``config``."""
    rc = lint_imports(config_filename=str(config), no_cache=True, no_logo=True)
    return rc, capsys.readouterr().out


def test_the_package_keeps_its_layer_contracts(capsys):
    rc, report = _lint(REPO / "pyproject.toml", capsys)
    assert rc == 0, report
    contracts = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"][
        "contracts"]
    assert "io-no-report" in {c["id"] for c in contracts}
    assert f"{len(contracts)} kept, 0 broken" in report, report


def test_the_contracts_see_imports_inside_functions(tmp_path, monkeypatch, capsys):
    """A probe package whose only upward import sits in a function body (and one under
    TYPE_CHECKING, which never runs): the layers contract reports the first, not the second."""
    pkg = tmp_path / "ects_probe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "high.py").write_text("from . import low\n")
    (pkg / "low.py").write_text(textwrap.dedent("""\
        from typing import TYPE_CHECKING
        if TYPE_CHECKING:
            from . import other
        def late():
            from . import high
            return high
        """))
    (pkg / "other.py").write_text("from . import high\n")
    (tmp_path / "contracts.toml").write_text(textwrap.dedent("""\
        [tool.importlinter]
        root_package = "ects_probe"
        exclude_type_checking_imports = true
        [[tool.importlinter.contracts]]
        name = "high over low"
        type = "layers"
        layers = ["ects_probe.high", "ects_probe.low"]
        [[tool.importlinter.contracts]]
        name = "low imports nothing of other"
        type = "forbidden"
        source_modules = ["ects_probe.low"]
        forbidden_modules = ["ects_probe.other"]
        """))
    monkeypatch.syspath_prepend(str(tmp_path))
    rc, report = _lint(tmp_path / "contracts.toml", capsys)
    assert rc == 1, report
    assert "ects_probe.low -> ects_probe.high (l.5)" in report, report
    assert "1 kept, 1 broken" in report, report


#: calls that load a file as a module
_FILE_LOADERS = {"spec_from_file_location", "run_path", "SourceFileLoader", "load_source"}


def test_no_test_imports_a_script():
    """Scripts are thin mains: what a test needs lives in ects_cli or tools/. No module of
    tests/ imports one of scripts/ by name, loads a file as a module, or puts scripts/
    on sys.path (running a script as a child process is fine)."""
    import ast

    scripts = {p.stem for p in (REPO / "scripts").glob("*.py")}
    found = []
    for f in sorted((REPO / "tests").glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            found += [f"{f.name}: import {n}" for n in names
                      if n.split(".")[0] in scripts | {"scripts"}]
            if isinstance(node, ast.Call):
                fn = node.func
                name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
                if name in _FILE_LOADERS:
                    found.append(f"{f.name}:{node.lineno}: {name}")
                if name == "insert" and "scripts" in ast.unparse(node):
                    found.append(f"{f.name}:{node.lineno}: scripts/ on sys.path")
    assert not found, found
