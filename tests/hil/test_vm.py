"""The VM runner's host-side preparation (runs on the host, not in the VM)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.hil.vm import (
    CACHE_FAILED,
    CACHE_MOUNT,
    CACHE_TAG,
    VmTools,
    cached_dirs,
    compile_bytecode,
    find_vng,
    guest_script,
    lowest_priority,
    vng_argv,
)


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


def test_the_guest_reads_the_project_and_the_interpreter_through_the_cached_share(tmp_path: Path) -> None:
    project, venv, prefix, work = (tmp_path / name for name in ("project", "project/.venv", "pyenv", "work"))
    cached = cached_dirs(project, work, prefixes=(str(venv), str(prefix)))
    assert cached == (project.resolve(), prefix.resolve())  # the venv inside the project is covered by it
    script = guest_script(["tests/hil"], python="python", rootdir=project, workdir=work, cached=cached)
    assert f"cache=loose {CACHE_TAG} {CACHE_MOUNT}" in script
    assert f"mount --bind {CACHE_MOUNT}{project.resolve()} {project.resolve()}" in script
    assert script.index(CACHE_MOUNT) < script.index("-m pytest")  # imports only after the binds


def test_a_dir_that_holds_the_workdir_stays_on_the_live_share(tmp_path: Path) -> None:
    project = tmp_path / "project"
    cached = cached_dirs(project, project / "tmp" / "hil-vm", prefixes=("/",))
    assert cached == ()  # the tests' own writes must reach the host, and the root is never bound over
    script = guest_script(["tests/hil"], python="python", rootdir=project, workdir=tmp_path, cached=cached)
    assert f"echo {CACHE_FAILED}" in script and "mount --bind" not in script


def test_vng_takes_the_cached_share_as_a_qemu_device(tmp_path: Path) -> None:
    """vng's own parser, in its dry run: a value for --qemu-opts that starts with '-' must not be read as an option."""
    vng = find_vng()
    kernels = sorted(Path("/boot").glob("vmlinuz-*"))
    if vng is None or not kernels:
        pytest.skip("no vng or no kernel image in /boot: the HIL VM cannot be booted on this machine")
    tools = VmTools(vng=vng, kernel=kernels[-1], kernel_version="")
    env = {**os.environ, "PATH": f"{vng.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    done = subprocess.run(
        [*vng_argv(tools, tmp_path, tmp_path / "guest.sh"), "--dry-run"],
        capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"mount_tag={CACHE_TAG}" in done.stdout + done.stderr


def test_the_vm_runs_below_every_host_test() -> None:
    """It runs beside the host's tests, which wait on wall time: it must only take the CPU they leave idle."""
    probe = "import os; print(os.sched_getscheduler(0), os.nice(0))"
    prefix = lowest_priority()
    assert prefix, "neither chrt nor nice on this machine"
    out = subprocess.run([*prefix, sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    policy, niceness = map(int, out.split())
    assert policy == os.SCHED_IDLE or niceness == 19
    tools = VmTools(vng=Path("/usr/bin/vng"), kernel=Path("/boot/vmlinuz"), kernel_version="")
    assert vng_argv(tools, Path("/tmp/w"), Path("/tmp/w/guest.sh"))[: len(prefix)] == prefix
