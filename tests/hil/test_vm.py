"""The VM runner's host-side preparation (runs on the host, not in the VM)."""

from __future__ import annotations

import sys
from pathlib import Path

from tests.hil.vm import compile_bytecode


def test_the_project_bytecode_is_written_before_the_boot(tmp_path: Path) -> None:
    (tmp_path / "src" / "pkg").mkdir(parents=True)
    (tmp_path / "src" / "pkg" / "mod.py").write_text("VALUE = 1\n")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_x.py").write_text("def test_x():\n    pass\n")
    assert compile_bytecode(sys.executable, tmp_path) is None
    tag = sys.implementation.cache_tag
    assert (tmp_path / "src" / "pkg" / "__pycache__" / f"mod.{tag}.pyc").is_file()
    assert (tmp_path / "tests" / "__pycache__" / f"test_x.{tag}.pyc").is_file()


def test_a_module_that_does_not_compile_is_reported_and_the_run_goes_on(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "broken.py").write_text("def f(:\n")
    why = compile_bytecode(sys.executable, tmp_path)
    assert why is not None and "compileall exited" in why and "broken.py" in why
