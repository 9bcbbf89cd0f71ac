"""The heartbeat watchdog on lockstep time: lost after the timeout, restored by a heartbeat."""

from __future__ import annotations

from titan_driver.clock import LockstepClock
from titan_driver.devices.heartbeat import HeartbeatWatchdog


def ticks(clock: LockstepClock, n: int) -> None:
    for _ in range(n):
        clock.tick()


def test_never_fed_is_not_alive_and_not_a_loss() -> None:
    dog = HeartbeatWatchdog(0.3, LockstepClock(0.01))
    assert dog.check() is False
    assert (dog.losses, dog.lost_at) == (0, None)


def test_lost_after_the_timeout_and_counted_once() -> None:
    clock = LockstepClock(0.01)
    dog = HeartbeatWatchdog(0.3, clock)
    dog.feed()
    ticks(clock, 29)
    assert dog.check() is True  # 0.29 s
    ticks(clock, 2)
    assert dog.check() is False  # 0.31 s
    assert dog.lost_at == clock.now()
    lost_at = dog.lost_at
    clock.tick()
    assert dog.check() is False
    assert (dog.losses, dog.lost_at) == (1, lost_at)


def test_feed_restores_and_a_second_loss_counts_again() -> None:
    clock = LockstepClock(0.01)
    dog = HeartbeatWatchdog(0.3, clock)
    dog.feed()
    ticks(clock, 40)
    assert not dog.check()
    dog.feed()
    assert dog.check() and dog.lost_at is None
    ticks(clock, 40)
    assert not dog.check()
    assert dog.losses == 2


def test_regular_heartbeats_keep_it_alive() -> None:
    clock = LockstepClock(0.002)
    dog = HeartbeatWatchdog(0.3, clock)
    for _ in range(20):  # a heartbeat every 0.1 s for 2 s
        dog.feed()
        ticks(clock, 50)
        assert dog.check()
    assert dog.losses == 0


def test_reset_forgets_the_node() -> None:
    clock = LockstepClock(0.01)
    dog = HeartbeatWatchdog(0.3, clock)
    dog.feed()
    dog.reset()
    assert not dog.check()
    assert dog.losses == 0
