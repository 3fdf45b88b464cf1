"""LoopWatchdog on an injected clock."""

from __future__ import annotations

from monospheres_daemon.loop_watchdog import LoopWatchdog


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_fires_once_per_stall_only_while_armed():
    clock = Clock()
    fired: list[float] = []
    dog = LoopWatchdog(0.3, fired.append, clock)
    dog.beat(armed=False)
    clock.t = 5.0
    assert dog.check() is None  # not streaming: a stall leaves nothing flying
    dog.beat(armed=True)
    clock.t = 5.2
    assert dog.check() is None
    clock.t = 5.4
    silence = dog.check()
    assert silence is not None and abs(silence - 0.4) < 1e-9 and fired == [silence]
    clock.t = 9.0
    assert dog.check() is None and len(fired) == 1  # once per stall
    dog.beat(armed=True)
    clock.t = 9.5
    assert dog.check() is not None and len(fired) == 2 and dog.trips == 2


def test_a_failing_hold_is_logged_not_raised():
    clock = Clock()

    def broken(_: float) -> None:
        raise RuntimeError("link down")

    dog = LoopWatchdog(0.1, broken, clock)
    dog.beat(armed=True)
    clock.t = 1.0
    assert dog.check() == 1.0
