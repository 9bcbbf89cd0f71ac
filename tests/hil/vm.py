"""Boot a virtme-ng VM with real SocketCAN and run pytest inside it.

The development and CI machines run a kernel without CAN (no AF_CAN, no vcan module), so the
hardware-in-the-loop tests boot Debian's kernel over the host's own files (DESIGN.md section 6),
create vcan0 in there and run the selected tests with the same Python. One VM serves a whole session.
The guest gets no TTY and no stdin, and its output goes through a pipe: vng opens the guest's stdout
and stderr as two separate files on /proc/self/fd/1, which clobber each other when that is a file.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

INSIDE_VM_ENV = "TITAN_HIL_INSIDE_VM"
"""Set to 1 in the guest: the inner pytest runs the HIL tests directly instead of booting another VM."""

TIMEOUT_ENV = "TITAN_HIL_TIMEOUT"
KERNEL_ENV = "TITAN_HIL_KERNEL"
DEFAULT_TIMEOUT_S = 50 * 60.0
LOCK_PATH = Path("/tmp/titan-hil-vm.lock")
"""One HIL VM at a time per machine: a second session waits for the first (they share few cores)."""

GUEST_UP = "TITAN_HIL_GUEST_UP"
VCAN_UP = "TITAN_HIL_VCAN_UP"
VCAN_FAILED = "TITAN_HIL_VCAN_FAILED"
CACHED = "TITAN_HIL_CACHED"
CACHE_FAILED = "TITAN_HIL_CACHE_FAILED"
PYTEST_EXIT = "TITAN_HIL_PYTEST_EXIT="

_VCAN_MODULE = "kernel/drivers/net/can/vcan.ko"


@dataclass(frozen=True)
class VmTools:
    """Everything needed to boot the HIL VM, found on this machine."""

    vng: Path
    kernel: Path
    kernel_version: str


@dataclass
class VmRun:
    """What happened to one VM run; `error` is None only if the inner pytest ran to its end."""

    log_path: Path
    junit_path: Path
    lock_wait_s: float = 0.0
    boot_s: float | None = None
    pytest_s: float | None = None
    wall_s: float = 0.0
    vcan_up: bool = False
    pytest_exit: int | None = None
    vng_exit: int | None = None
    timed_out: bool = False
    cancelled: bool = False
    bytecode_error: str | None = None
    """Why the project's bytecode could not be written before the boot (slower imports in the guest), or None."""
    cache_error: str | None = None
    """Why the guest reads the interpreter and the project through the uncached root (slower imports), or None."""
    error: str | None = None


@dataclass(frozen=True)
class CaseResult:
    """One inner test's result from the junit file."""

    outcome: str  # "passed", "failed" or "skipped"
    message: str
    duration: float
    sections: tuple[tuple[str, str], ...] = ()  # (title, text) of its captured log, stdout and stderr


def _version_key(text: str) -> list[tuple[int, str]]:
    return [(int(part), "") if part.isdigit() else (-1, part) for part in re.split(r"(\d+)", text)]


def _has_vcan(version: str) -> bool:
    moddir = Path("/lib/modules") / version
    return any(moddir.glob(_VCAN_MODULE + "*"))


def find_vng() -> Path | None:
    """vng on PATH, else next to this interpreter (the venv's bin is often not on PATH)."""
    found = shutil.which("vng")
    if found:
        return Path(found)
    beside = Path(sys.executable).parent / "vng"
    return beside if beside.is_file() and os.access(beside, os.X_OK) else None


def find_vm_tools() -> tuple[VmTools | None, str]:
    """The VM's tools, or None and every reason why the VM cannot be used here."""
    reasons: list[str] = []
    if os.geteuid() != 0:
        reasons.append("not root (the VM must read /boot/vmlinuz-* and load kernel modules)")
    if shutil.which("qemu-system-x86_64") is None:
        reasons.append("no qemu-system-x86_64 (apt-get install qemu-system-x86)")
    if shutil.which("modprobe") is None and not Path("/usr/sbin/modprobe").exists():
        reasons.append("no modprobe (apt-get install kmod)")
    if shutil.which("busybox") is None:
        reasons.append("no busybox (apt-get install busybox-static)")
    vng = find_vng()
    if vng is None:
        reasons.append("no vng (pip install virtme-ng)")
    kernel, version = _pick_kernel(reasons)
    if reasons or vng is None or kernel is None:
        return None, "; ".join(reasons)
    return VmTools(vng=vng, kernel=kernel, kernel_version=version), ""


def _pick_kernel(reasons: list[str]) -> tuple[Path | None, str]:
    override = os.environ.get(KERNEL_ENV)
    if override:
        kernel = Path(override)
        version = kernel.name.removeprefix("vmlinuz-")
        if not kernel.is_file():
            reasons.append(f"{KERNEL_ENV}={override} is not a file")
            return None, ""
        if not _has_vcan(version):
            reasons.append(f"kernel {version} has no vcan module under /lib/modules/{version}")
            return None, ""
        return kernel, version
    images = sorted(Path("/boot").glob("vmlinuz-*"), key=lambda p: _version_key(p.name), reverse=True)
    if not images:
        reasons.append("no kernel image /boot/vmlinuz-* (apt-get install linux-image-amd64)")
        return None, ""
    for image in images:
        version = image.name.removeprefix("vmlinuz-")
        if _has_vcan(version):
            return image, version
    reasons.append(f"no kernel in /boot has a vcan module under /lib/modules ({images[0].name})")
    return None, ""


def timeout_s() -> float:
    """The hard wall-clock limit of one VM run, from TITAN_HIL_TIMEOUT (seconds) or 50 min.

    The limit is there to end a hung guest, not to time the tests: the emulated VM's speed follows the host's
    load (booted in 17 s on one day, 55 s on another, the hand-controller pair 5 min and over 20 min).
    """
    raw = os.environ.get(TIMEOUT_ENV)
    if not raw:
        return DEFAULT_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{TIMEOUT_ENV}={raw!r} is not a number of seconds") from None
    if value <= 0:
        raise ValueError(f"{TIMEOUT_ENV}={raw!r} must be positive")
    return value


def guest_script(
    nodeids: list[str], *, python: str, rootdir: Path, workdir: Path, cached: tuple[Path, ...] = ()
) -> str:
    """The shell script the guest runs: vcan0 up, `cached` dirs through the cached share, then the inner pytest."""
    passed_env = {k: v for k, v in os.environ.items() if k == "CI" or k.startswith("TITAN_")}
    passed_env.pop(INSIDE_VM_ENV, None)
    exports = "".join(f"export {k}={shlex.quote(v)}\n" for k, v in sorted(passed_env.items()))
    argv = [
        python, "-m", "pytest", *nodeids,
        f"--junitxml={workdir / 'junit.xml'}",
        "-o", "junit_logging=all",
        "-p", "no:cacheprovider",
        # no HIL test uses hypothesis, and its plugin's import is about 0.8 of the 2 s a collection of tests/hil
        # takes on the host: about half a minute of the emulated VM's
        "-p", "no:hypothesispytest",
        f"--basetemp={workdir / 'tmp'}",
        f"--rootdir={rootdir}",
        "-q",
    ]  # fmt: skip
    return (
        "#!/bin/sh\n"
        f"echo {GUEST_UP} $(uname -r)\n"
        "if ! { modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0; }; then\n"
        f"    echo {VCAN_FAILED}; exit 97\n"
        "fi\n"
        f"echo {VCAN_UP}\n"
        "modprobe uinput || echo 'modprobe uinput failed: the hand-controller tests will say so'\n"
        f"{_cache_script(cached)}"
        f"{exports}"
        f"export {INSIDE_VM_ENV}=1 PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 HOME=/tmp\n"
        f"cd {shlex.quote(str(rootdir))} || exit 98\n"
        f"{shlex.join(argv)}\n"
        "rc=$?\n"
        f"echo {PYTEST_EXIT}$rc\n"
        "exit $rc\n"
    )


CACHE_TAG = "titanhost"
CACHE_MOUNT = "/run/titan-host"
"""The host's root, shared a second time, read-only, and mounted in the guest with the page cache on.

vng mounts the guest's root over 9p without a cache: every stat and read of an import goes to the host
through the emulated virtio queue. Python's imports are thousands of those, so a process took 2-5 s to run
`pass` in the VM and 20 s to import `can`; through this cached share 1.3 s and 6-9 s, numpy 18 s -> 4 s
(measured in one VM, same boot). Nothing under the cached dirs changes while the guest runs: the bytecode is
written before the boot and the tests write only to the workdir, which keeps its own uncached share."""


def cached_dirs(rootdir: Path, workdir: Path, prefixes: tuple[str, ...] = ()) -> tuple[Path, ...]:
    """The dirs the guest reads through the cached share: the project, the venv and the interpreter's prefix.

    A dir inside another is covered by it; one that holds the workdir (which must stay a live, writable
    share) and the root itself are left on the uncached root.
    """
    candidates = {Path(os.path.realpath(d)) for d in (rootdir, *(prefixes or (sys.prefix, sys.base_prefix)))}
    work = Path(os.path.realpath(workdir))
    kept = [d for d in candidates if d != Path("/") and not work.is_relative_to(d)]
    return tuple(sorted(d for d in kept if not any(d != o and d.is_relative_to(o) for o in kept)))


def _cache_script(cached: tuple[Path, ...]) -> str:
    """Mount the cached share and bind `cached` over the uncached root; any failure is said and the run goes on."""
    if not cached:
        return f"echo {CACHE_FAILED} no dir to cache\n"
    binds = " && ".join(f"mount --bind {shlex.quote(CACHE_MOUNT + str(d))} {shlex.quote(str(d))}" for d in cached)
    return (
        f"if mkdir -p {CACHE_MOUNT} && mount -n -t 9p -o ro,trans=virtio,version=9p2000.L,access=any,"
        f"msize=524288,cache=loose {CACHE_TAG} {CACHE_MOUNT} && {binds}; then\n"
        f"    echo {CACHED} {shlex.quote(' '.join(map(str, cached)))}\n"
        "else\n"
        f"    echo {CACHE_FAILED} mount or bind failed\n"
        "fi\n"
    )


def lowest_priority() -> list[str]:
    """A prefix that runs a command at the lowest CPU priority there is: SCHED_IDLE (chrt), else nice 19.

    The VM runs beside the host's tests (conftest.py): most of those wait on wall-clock time (timeouts,
    rates, watchdogs at their defaults) and leave about half of the two CPUs idle, which the emulated guest
    can take. Below everything else it is never given a CPU a host test wants; it still shares the caches and
    the hypervisor's attention, which changed their timing enough to show a lockstep race (since fixed: the
    simulator's answers to a SYNC are whole). The guest's own tests keep to lockstep time.
    """
    with contextlib.suppress(OSError):
        if shutil.which("chrt") and subprocess.run(["chrt", "--idle", "0", "true"], check=False).returncode == 0:
            return ["chrt", "--idle", "0"]
    return ["nice", "-n", "19"] if shutil.which("nice") else []


def vng_argv(tools: VmTools, workdir: Path, script: Path) -> list[str]:
    """vng's command line: no KVM (it hangs on these machines), kernel log on stderr, run and exit."""
    return [
        *lowest_priority(),
        str(tools.vng), "--run", str(tools.kernel),
        "--disable-kvm", "--memory", "2G", "--cpus", "2",
        "--verbose",  # the kernel's log into the guest log: the clue when a boot fails
        "--force-9p",  # qemu 7.2's C virtiofsd fails here, and vng would wait ~6 s for it first
        "--rwdir", str(workdir),
        (  # one argument with '=': argparse would take a separate value starting with '-' for an option
            f"--qemu-opts=-fsdev local,id={CACHE_TAG},path=/,security_model=none,readonly=on,multidevs=remap "
            f"-device virtio-9p-pci,fsdev={CACHE_TAG},mount_tag={CACHE_TAG}"
        ),
        "--exec", f"sh {shlex.quote(str(script))}",
    ]  # fmt: skip


BYTECODE_DIRS = ("src", "sim_device", "tests", "benchmarks")
"""The project's own sources, compiled on the host before the VM boots. The guest cannot write bytecode (its
root is the host's, read-only) and these machines set PYTHONDONTWRITEBYTECODE, so without this every process
in the guest compiled every project module again: measured in the VM, importing the telemetry side took 70 s
without bytecode and 37-45 s with it, the driver's modules 98 s and 54 s (on the host: 1 s to compile all)."""


def compile_bytecode(python: str, rootdir: Path) -> str | None:
    """Write the project's bytecode (``__pycache__``, ignored by git); None, or why not (the run goes on)."""
    dirs = [str(rootdir / d) for d in BYTECODE_DIRS if (rootdir / d).is_dir()]
    try:
        done = subprocess.run(
            [python, "-m", "compileall", "-q", "-j", "0", *dirs], capture_output=True, text=True, timeout=300
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"compileall did not run: {exc}"
    return None if done.returncode == 0 else f"compileall exited {done.returncode}: {done.stdout[-500:]}"


def run_pytest_in_vm(
    tools: VmTools,
    nodeids: list[str],
    *,
    python: str,
    rootdir: Path,
    workdir: Path,
    limit_s: float,
    cancel: threading.Event | None = None,
) -> VmRun:
    """Boot the VM, run the inner pytest on `nodeids`, wait at most `limit_s` in total (or until `cancel`)."""
    workdir.mkdir(parents=True, exist_ok=True)
    script = workdir / "guest.sh"
    cached = cached_dirs(rootdir, workdir)
    script.write_text(guest_script(nodeids, python=python, rootdir=rootdir, workdir=workdir, cached=cached))
    run = VmRun(log_path=workdir / "vm.log", junit_path=workdir / "junit.xml")
    run.junit_path.unlink(missing_ok=True)
    run.bytecode_error = compile_bytecode(python, rootdir)
    env = dict(os.environ)
    env["PATH"] = f"{tools.vng.parent}{os.pathsep}{env.get('PATH', '')}"  # vng runs virtme-run from PATH
    env.pop(INSIDE_VM_ENV, None)
    with _machine_lock(limit_s) as waited:
        run.lock_wait_s = waited
        if waited < 0:
            run.error = f"another HIL VM held {LOCK_PATH} for longer than {limit_s:.0f} s ({TIMEOUT_ENV})"
            return run
        _boot_and_wait(tools, workdir, script, rootdir, env, limit_s, run, cancel or threading.Event())
    run.error = _diagnose(run, limit_s)
    return run


@contextlib.contextmanager
def _machine_lock(limit_s: float) -> Iterator[float]:
    """Hold the machine-wide VM lock; yields the seconds waited for it, or -1 if it never came."""
    start = time.monotonic()
    with LOCK_PATH.open("a") as handle:
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() - start > limit_s:
                    yield -1.0
                    return
                time.sleep(1.0)
        try:
            yield time.monotonic() - start
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _boot_and_wait(
    tools: VmTools,
    workdir: Path,
    script: Path,
    rootdir: Path,
    env: dict[str, str],
    limit_s: float,
    run: VmRun,
    cancel: threading.Event,
) -> None:
    start = time.monotonic()
    argv = vng_argv(tools, workdir, script)  # once: its priority prefix is probed with a process
    with run.log_path.open("w", encoding="utf-8", errors="replace") as log:
        log.write(f"$ {shlex.join(argv)}\n")
        log.flush()
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            cwd=rootdir,
            env=env,
            start_new_session=True,
        )
        reader = threading.Thread(target=_pump, args=(proc, log, run, start), daemon=True)
        reader.start()
        try:
            while run.vng_exit is None:
                if cancel.is_set():
                    run.cancelled = True
                    break
                if time.monotonic() - start > limit_s:
                    run.timed_out = True
                    break
                with contextlib.suppress(subprocess.TimeoutExpired):
                    run.vng_exit = proc.wait(timeout=0.5)
        finally:
            if proc.poll() is None:  # timed out, cancelled or interrupted (Ctrl-C): never leave a qemu behind
                _kill_group(proc)
        reader.join(timeout=10)
    run.wall_s = time.monotonic() - start


def _pump(proc: subprocess.Popen[bytes], log, run: VmRun, start: float) -> None:
    assert proc.stdout is not None
    for raw in proc.stdout:
        line = raw.decode("utf-8", errors="replace").replace("\r", "")
        log.write(line)
        log.flush()
        if run.boot_s is None and line.startswith(GUEST_UP):
            run.boot_s = time.monotonic() - start
        elif line.startswith(CACHE_FAILED):
            run.cache_error = line[len(CACHE_FAILED) :].strip()
        elif line.startswith(VCAN_UP):
            run.vcan_up = True
            run.pytest_s = -(time.monotonic() - start)
        elif line.startswith(PYTEST_EXIT):
            run.pytest_s = (run.pytest_s or 0.0) + time.monotonic() - start
            with contextlib.suppress(ValueError):
                run.pytest_exit = int(line[len(PYTEST_EXIT) :].strip())


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM the vng/qemu process group, then SIGKILL what is left."""
    for sig, grace in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=grace)
            return
        except subprocess.TimeoutExpired:
            continue


def _diagnose(run: VmRun, limit_s: float) -> str | None:
    if run.cancelled:
        return "the HIL VM run was stopped before its end (the session ended or was interrupted)"
    if run.timed_out:
        where = "the guest never came up" if run.boot_s is None else f"booted in {run.boot_s:.0f} s"
        return f"the HIL VM run hit its hard limit of {limit_s:.0f} s ({TIMEOUT_ENV}) and was killed; {where}"
    if run.boot_s is None:
        return f"the HIL VM did not boot (vng exited with {run.vng_exit} before the guest ran its script)"
    if not run.vcan_up:
        return "the HIL VM booted but could not set up vcan0 (modprobe vcan / ip link add failed)"
    if run.pytest_exit is None:
        return f"the inner pytest did not finish (vng exited with {run.vng_exit})"
    if not run.junit_path.exists():
        return f"the inner pytest exited with {run.pytest_exit} and wrote no junit file"
    return None


def log_tail(path: Path, lines: int = 40) -> str:
    """The last `lines` lines of a log file, or a note that it is missing."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        return f"(no log: {exc})"
    return "\n".join(text.splitlines()[-lines:])


def junit_key(nodeid: str) -> tuple[str, str]:
    """(classname, name) under which pytest's junitxml records `nodeid` (its mangle_test_address)."""
    path, bracket, params = nodeid.partition("[")
    names = path.split("::")
    names[0] = re.sub(r"\.py$", "", names[0].replace("/", "."))
    names[-1] += bracket + params
    return ".".join(names[:-1]), names[-1]


_CAPTURE_BANNER = re.compile(r"^-+ Captured (Log|Out|Err) -+$", re.MULTILINE)
_SECTION_TITLES = {"Log": "Captured log (in the VM)", "Out": "Captured stdout (in the VM)"}


def _captured_sections(case: ET.Element) -> tuple[tuple[str, str], ...]:
    """The non-empty captured outputs junitxml stored (junit_logging=all), each under its banner."""
    sections = []
    for tag in ("system-out", "system-err"):
        for node in case.iter(tag):
            pieces = _CAPTURE_BANNER.split(node.text or "")
            for kind, text in zip(pieces[1::2], pieces[2::2], strict=True):
                if text.strip():
                    sections.append((_SECTION_TITLES.get(kind, "Captured stderr (in the VM)"), text.strip("\n")))
    return tuple(sections)


def parse_junit(path: Path) -> dict[tuple[str, str], CaseResult]:
    """Inner results by junit (classname, name), with failure texts and captured output."""
    results: dict[tuple[str, str], CaseResult] = {}
    for case in ET.parse(path).getroot().iter("testcase"):
        key = (case.get("classname", ""), case.get("name", ""))
        duration = float(case.get("time", "0") or 0)
        sections = _captured_sections(case)
        bad = [child for child in case if child.tag in ("failure", "error")]
        skipped = case.find("skipped")
        if bad:
            text = "\n".join(f"[{c.tag} in the VM] {c.get('message', '')}\n{c.text or ''}" for c in bad)
            results[key] = CaseResult("failed", text, duration, sections)
        elif skipped is not None:
            reason = skipped.get("message", "") or (skipped.text or "")
            results[key] = CaseResult("skipped", reason, duration, sections)
        else:
            results[key] = CaseResult("passed", "", duration, sections)
    return results
