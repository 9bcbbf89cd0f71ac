"""Threads started at a receive priority, and the caller's own scheduling left as it was."""

from __future__ import annotations

import os
import threading

import pytest

from tests.station_fixture import fifo_permitted
from titan_driver.wire import endpoints
from titan_driver.wire.endpoints import threads_started_at

needs_fifo = pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO is not permitted here")


def scheduling(tid: int = 0) -> tuple[int, int]:
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority


@needs_fifo
def test_a_thread_started_inside_runs_at_the_level_and_the_caller_gets_its_own_back() -> None:
    before, seen = scheduling(), []
    with threads_started_at(2) as got:
        worker = threading.Thread(target=lambda: seen.append(scheduling(threading.get_native_id())))
        worker.start()
    worker.join()
    assert got == "SCHED_FIFO 2"
    assert seen == [(os.SCHED_FIFO, 2)]
    assert scheduling() == before


@needs_fifo
def test_the_caller_gets_its_scheduling_back_when_the_body_fails() -> None:
    before = scheduling()
    with pytest.raises(RuntimeError), threads_started_at(2):
        assert scheduling() == (os.SCHED_FIFO, 2)
        raise RuntimeError("the session did not open")
    assert scheduling() == before


def test_a_refused_level_is_said_and_the_body_runs_as_usual(monkeypatch) -> None:
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(endpoints.os, "sched_setscheduler", refuse)
    ran = []
    with threads_started_at(1) as got:
        ran.append(True)
    assert ran == [True]
    assert got == "SCHED_OTHER (SCHED_FIFO 1 not permitted: Operation not permitted)"


def test_no_level_changes_nothing(monkeypatch) -> None:
    monkeypatch.setattr(endpoints.os, "sched_setscheduler", lambda *a: pytest.fail("no level: no system call"))
    with threads_started_at(0) as got:
        pass
    assert got == "SCHED_OTHER"
