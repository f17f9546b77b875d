"""Stopping on SIGTERM and SIGINT: the running run ends KILLED, never RUNNING forever.

A signal raises at once, except inside the training loop, where it is raised at the next
step: raised in the middle of a tracking call it would surface as a database error and
the run would end FAILED instead of KILLED.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator

_ASKED: list[int] = []  # the signals that asked this process to stop
_IN_TRAINING: list[bool] = []  # non-empty while a training loop runs


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is (the running run ends KILLED), but exit status 143."""


def raise_if_asked() -> None:
    if _ASKED:
        raise Terminated("SIGTERM") if _ASKED[0] == signal.SIGTERM else KeyboardInterrupt()


def asked() -> bool:
    """Whether a signal has asked this process to stop."""
    return bool(_ASKED)


def handle(signum, frame, wait: bool = False) -> None:
    """The handler: stop now, or at the next training step (``wait``: only there)."""
    _ASKED.append(signum)
    if not (_IN_TRAINING or wait):
        raise_if_asked()


def stop_on_signals(sigint: bool = True) -> None:
    """From now on SIGTERM (and SIGINT, unless ``sigint`` is False) stop this process,
    SIGINT even where the shell that started it in the background set it to be ignored."""
    signal.signal(signal.SIGTERM, handle)
    signal.signal(signal.SIGINT, handle if sigint else signal.SIG_IGN)


def training_steps(count: int) -> Iterator[int]:
    """1..count, for the training loop: a stop asked for meanwhile is raised between steps."""
    _IN_TRAINING.append(True)
    try:
        for step in range(1, count + 1):
            raise_if_asked()
            yield step
    finally:
        _IN_TRAINING.pop()
