"""The layer contracts of ``ects_cli`` (pyproject.toml, ``[tool.importlinter]``), checked by
import-linter: commands > tasks > solvers > problems > scene, solvers importing neither io
nor scene, problems importing no solver, report importing no task, and no import cycle
between the modules of any package. Imports inside functions count; the one known
exception is an explicit, commented ``ignore_imports`` entry there.
"""

from __future__ import annotations

import textwrap

from importlinter.cli import lint_imports

from conftest import REPO


def _lint(config, capsys) -> tuple[int, str]:
    """import-linter's exit code and its report for the contracts of ``config``."""
    rc = lint_imports(config_filename=str(config), no_cache=True, no_logo=True)
    return rc, capsys.readouterr().out


def test_the_package_keeps_its_layer_contracts(capsys):
    rc, report = _lint(REPO / "pyproject.toml", capsys)
    assert rc == 0, report
    assert "5 kept, 0 broken" in report, report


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
