"""Hardware-in-the-loop plumbing: where the `hil` tests run, and their fixtures.

Tests marked `@pytest.mark.hil` need real SocketCAN vcan0. In order of preference they run:
1. directly, if a socketcan bus opens on this machine's vcan0 (also the case inside the VM);
2. inside ONE virtme-ng VM for the whole session (see vm.py), each outer item then reporting the
   result of the same test inside; a VM that does not boot fails them with the guest log's tail.
   The VM starts with the session and runs beside the host's other tests, at the lowest CPU priority
   (they mostly wait on wall time: it takes the CPU they leave idle); the HIL items run last and wait
   for its results;
3. nowhere: skipped with the reason, or failed when CI=true (CI must run them, not skip them).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

try:
    from . import vm
except ImportError:  # tests/ is not a package: conftest is imported with its own directory on sys.path
    import vm

CHANNEL = "vcan0"
_STATE = pytest.StashKey["_HilState"]()
_SPAWNED = pytest.StashKey[list["SpawnedProcess"]]()
_STOP_GRACE_S = 10.0


def _on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def _host_vcan_error(channel: str = CHANNEL) -> str | None:
    """None if a python-can socketcan bus opens on `channel` here, else why not."""
    try:
        import can

        bus = can.Bus(interface="socketcan", channel=channel)
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"
    bus.shutdown()
    return None


@dataclass
class _HilState:
    """Where this session's HIL tests run; decided once, at the first HIL test."""

    mode: str = ""  # "host", "vm", "skip" or "fail"
    reason: str = ""
    tools: vm.VmTools | None = None
    run: vm.VmRun | None = None
    results: dict[tuple[str, str], vm.CaseResult] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    host_start: float | None = None
    host_end: float | None = None
    runner: threading.Thread | None = None
    """The VM run beside the host's tests (started with the session's test loop)."""
    cancel: threading.Event = field(default_factory=threading.Event)
    vm_start: float | None = None
    """When the VM run started, and when the first HIL item began to wait for it (monotonic s)."""
    waited_from: float | None = None


def _state(config: pytest.Config) -> _HilState:
    if _STATE not in config.stash:
        config.stash[_STATE] = _HilState()
    return config.stash[_STATE]


def _decide(state: _HilState) -> None:
    host_error = _host_vcan_error()
    if host_error is None:
        state.mode = "host"
        return
    if os.environ.get(vm.INSIDE_VM_ENV) == "1":
        state.mode, state.reason = "fail", f"inside the HIL VM but vcan0 does not open ({host_error})"
        return
    tools, why_not = vm.find_vm_tools()
    if tools is not None:
        state.mode, state.tools = "vm", tools
        return
    state.mode = "fail" if _on_ci() else "skip"
    state.reason = f"no SocketCAN vcan0 here ({host_error}) and no VM for it: {why_not}"
    if state.mode == "fail":
        state.reason += " [CI=true: HIL tests must run, not skip]"


def _is_hil(item: pytest.Item) -> bool:
    return item.get_closest_marker("hil") is not None


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    """HIL items last (in their own order): the VM runs them while the host's tests run."""
    items[:] = [i for i in items if not _is_hil(i)] + [i for i in items if _is_hil(i)]


@pytest.hookimpl(tryfirst=True)
def pytest_runtestloop(session: pytest.Session) -> None:
    """Start the session's VM run in the background, before the first test, if HIL items will go to it."""
    if session.config.option.collectonly or not any(_is_hil(i) for i in session.items):
        return
    state = _state(session.config)
    if not state.mode:
        _decide(state)
    if state.mode == "vm" and state.run is None and state.runner is None:
        state.vm_start = time.monotonic()
        # The workdir here, in the session's thread: pytest's tmp_path_factory is not thread-safe (its base dir,
        # made on first use by this thread and by the first test's tmp_path at once, came out two different
        # dirs, and a test's tmp_path raised "is not a normalized and relative path").
        workdir = _vm_workdir(session)
        args = (session, state, workdir)
        state.runner = threading.Thread(target=_run_vm_beside, args=args, name="hil-vm", daemon=True)
        state.runner.start()


def pytest_sessionfinish(session: pytest.Session) -> None:
    """An interrupted or shortened session (-x, Ctrl-C) never leaves a VM running behind it."""
    state = _state(session.config)
    if state.runner is not None and state.runner.is_alive():
        state.cancel.set()
        state.runner.join(timeout=30)


def _wait_for_vm(state: _HilState, session: pytest.Session) -> None:
    """Until the VM run's results are in (a finished run returns at once)."""
    if state.runner is None:
        if state.run is None:  # no test loop started it (a plugin ran the items another way): run it now
            _run_vm(session, state, _vm_workdir(session))
        return
    if state.waited_from is None:
        state.waited_from = time.monotonic()
    state.runner.join()


def _run_vm_beside(session: pytest.Session, state: _HilState, workdir: Path) -> None:
    """The runner thread's body: whatever goes wrong becomes the run's error, which fails the HIL items."""
    try:
        _run_vm(session, state, workdir)
    except Exception as exc:
        log = Path(tempfile.gettempdir()) / "titan-hil-vm-unstarted.log"
        state.run = vm.VmRun(log_path=log, junit_path=log.with_suffix(".xml"), error=f"the VM run raised {exc!r}")


def _vm_workdir(session: pytest.Session) -> Path:
    factory = getattr(session.config, "_tmp_path_factory", None)  # what the tmp_path_factory fixture uses
    return factory.mktemp("hil-vm") if factory else Path(tempfile.mkdtemp(prefix="titan-hil-vm-"))


def _run_vm(session: pytest.Session, state: _HilState, workdir: Path) -> None:
    assert state.tools is not None
    nodeids = [item.nodeid for item in session.items if _is_hil(item)]
    try:
        limit = vm.timeout_s()
    except ValueError as exc:
        state.run = vm.VmRun(log_path=workdir / "vm.log", junit_path=workdir / "junit.xml", error=str(exc))
        return
    state.run = vm.run_pytest_in_vm(
        state.tools,
        nodeids,
        python=sys.executable,
        rootdir=session.config.rootpath,
        workdir=workdir,
        limit_s=limit,
        cancel=state.cancel,
    )
    if state.run.junit_path.exists():
        try:
            state.results = vm.parse_junit(state.run.junit_path)
        except Exception as exc:
            state.run.error = state.run.error or f"unreadable junit file {state.run.junit_path}: {exc}"


def _vm_outcome(state: _HilState, item: pytest.Item) -> vm.CaseResult:
    run = state.run
    assert run is not None
    result = state.results.get(vm.junit_key(item.nodeid))
    if result is not None:
        return result
    why = run.error or f"no result for {item.nodeid} in {run.junit_path}"
    tail = vm.log_tail(run.log_path)
    return vm.CaseResult("failed", f"{why}\n--- last lines of the guest log {run.log_path} ---\n{tail}", 0.0)


def _report(
    item: pytest.Item,
    when: str,
    outcome: str,
    longrepr: object,
    duration: float = 0.0,
    sections: tuple[tuple[str, str], ...] = (),
) -> None:
    now = time.time()
    report = pytest.TestReport(
        nodeid=item.nodeid,
        location=item.location,
        keywords={name: 1 for name in item.keywords},
        outcome=outcome,  # type: ignore[arg-type]
        longrepr=longrepr,  # type: ignore[arg-type]
        when=when,  # type: ignore[arg-type]
        sections=sections,
        duration=duration,
        start=now - duration,
        stop=now,
    )
    item.ihook.pytest_runtest_logreport(report=report)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> bool | None:
    """Report HIL items that cannot run here: from the VM's results, or skipped/failed with the reason."""
    if not _is_hil(item):
        return None
    state = _state(item.config)
    if not state.mode:
        _decide(state)
    if state.mode == "host":
        return None
    if state.mode == "vm":
        _wait_for_vm(state, item.session)
        result = _vm_outcome(state, item)
    else:
        result = vm.CaseResult("skipped" if state.mode == "skip" else "failed", state.reason, 0.0)
    outcome, text = result.outcome, result.message
    state.counts[outcome] = state.counts.get(outcome, 0) + 1

    item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    lineno = item.location[1]
    if outcome == "skipped":
        _report(item, "setup", "skipped", (str(item.path), (lineno or 0) + 1, f"Skipped: {text}"))
    else:
        _report(item, "setup", "passed", None)
        longrepr = text if outcome == "failed" else None
        _report(item, "call", outcome, longrepr, result.duration, result.sections)
    _report(item, "teardown", "passed", None)
    item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    with contextlib.suppress(AttributeError):  # what runtestprotocol's teardown would have done
        item.session._setupstate.teardown_exact(nextitem)
    return True


def pytest_runtest_setup(item: pytest.Item) -> None:
    state = _state(item.config)
    if _is_hil(item) and state.mode == "host":
        if state.host_start is None:
            state.host_start = time.monotonic()
        state.counts["ran"] = state.counts.get("ran", 0) + 1


def pytest_runtest_teardown(item: pytest.Item) -> None:
    state = _state(item.config)
    if _is_hil(item) and state.mode == "host":
        state.host_end = time.monotonic()


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    state = _state(config)
    if not state.mode:
        return
    if state.mode == "host":
        n = state.counts.get("ran", 0)
        seconds = (state.host_end or time.monotonic()) - (state.host_start or time.monotonic())
        where = "inside the HIL VM" if os.environ.get(vm.INSIDE_VM_ENV) == "1" else "on the host's vcan0"
        line = f"HIL: ran {n} tests {where} in {seconds:.1f} s"
    elif state.mode == "vm" and state.run is not None and state.tools is not None:
        n = sum(state.counts.values())
        run = state.run
        boot = "did not boot" if run.boot_s is None else f"boot {run.boot_s:.1f} s"
        if run.pytest_s is not None and run.pytest_s > 0:
            boot += f", inner pytest {run.pytest_s:.1f} s"
        if run.lock_wait_s >= 1:
            boot += f", after waiting {run.lock_wait_s:.0f} s for another HIL VM"
        if state.vm_start is not None and state.waited_from is not None:
            beside = state.waited_from - state.vm_start
            boot += f"; {min(beside, run.wall_s):.0f} s of it beside the host's tests"
        line = (
            f"HIL: ran {n} tests on vcan0 inside a virtme-ng VM (kernel {state.tools.kernel_version}) "
            f"in {run.wall_s:.1f} s ({boot}); guest log {run.log_path}"
        )
        if run.bytecode_error:
            line += f"\nHIL: no project bytecode written before the boot (slower imports): {run.bytecode_error}"
        if run.cache_error:
            line += f"\nHIL: the guest reads the project through the uncached root (slower imports): {run.cache_error}"
        if run.error:
            line += f"\nHIL: VM run FAILED: {run.error}"
    else:
        n = sum(state.counts.values())
        line = f"HIL: {n} tests {'FAILED' if state.mode == 'fail' else 'skipped'}: {state.reason}"
    terminalreporter.write_sep("-", "hardware in the loop")
    terminalreporter.write_line(line)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """Attach the logs of processes started with `spawn` to a failing report (stopping them first)."""
    report = yield
    spawned = item.stash.get(_SPAWNED, [])
    if report.failed and spawned:
        for proc in spawned:
            proc.stop()
            title = f"spawned {proc.name} (exit {proc.returncode}) log {proc.log_path}"
            if hasattr(report.longrepr, "addsection"):
                report.longrepr.addsection(title, proc.read_log())
            else:
                report.sections.append((title, proc.read_log()))
    return report


@dataclass
class SpawnedProcess:
    """A process started by the `spawn` fixture: its Popen, and its stdout+stderr in one log file."""

    name: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen[bytes]

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def read_log(self) -> str:
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def wait(self, timeout: float) -> int:
        """Exit status, waiting at most `timeout` s (raises subprocess.TimeoutExpired)."""
        return self.popen.wait(timeout=timeout)

    def stop(self, grace_s: float = _STOP_GRACE_S) -> int | None:
        """SIGTERM, then SIGKILL after `grace_s`; its whole process group. Idempotent."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(timeout=grace_s)
        return self.popen.poll()


@pytest.fixture
def can_channel() -> str:
    """The SocketCAN channel of the HIL tests."""
    return CHANNEL


@pytest.fixture
def spawn(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., SpawnedProcess]]:
    """Start a subprocess: spawn(argv, env=None, name=None, cwd=None) -> SpawnedProcess.

    `env` is added to this process's environment (PYTHONUNBUFFERED=1 by default, so logs are live).
    Output goes to <tmp_path>/<name>.log; every process is stopped (SIGTERM, then SIGKILL) at the
    end of the test, and a failing test's report shows the logs.
    """
    started: list[SpawnedProcess] = []
    request.node.stash[_SPAWNED] = started

    def start(
        argv: Sequence[str],
        env: Mapping[str, str] | None = None,
        name: str | None = None,
        cwd: str | Path | None = None,
    ) -> SpawnedProcess:
        if isinstance(argv, str) or not argv:
            raise TypeError(f"spawn needs a non-empty list of arguments, got {argv!r}")
        label = name or f"{Path(argv[0]).name}-{len(started)}"
        log_path = tmp_path / f"{label}.log"
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        with log_path.open("wb") as log:
            popen = subprocess.Popen(
                list(argv),
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=full_env,
                cwd=cwd,
                start_new_session=True,
            )
        proc = SpawnedProcess(name=label, argv=list(argv), log_path=log_path, popen=popen)
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        proc.stop()
