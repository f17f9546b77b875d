"""Stopping on SIGTERM and SIGINT: the running run ends KILLED, never RUNNING forever.

The first signal raises at once, except where it is held: inside the training loop (it is
raised at the next step) and while a run is being created or ended in the store (raised
right after), since raised in the middle of a tracking call it would surface as a database
error, or leave a run without its status. Later signals are only recorded: the first one
is already stopping the process, and raising again would cut its clean-up short.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

_ASKED: list[int] = []  # the signals that asked this process to stop
_HELD: list[bool] = []  # non-empty while a signal must wait (training, store writes)


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is (the running run ends KILLED), but exit status 143."""


def raise_if_asked() -> None:
    if _ASKED:
        raise Terminated("SIGTERM") if _ASKED[0] == signal.SIGTERM else KeyboardInterrupt()


def asked() -> bool:
    """Whether a signal has asked this process to stop."""
    return bool(_ASKED)


def handle(signum, frame, wait: bool = False) -> None:
    """The handler: stop now, or where the hold ends (``wait``: only there)."""
    first = not _ASKED
    _ASKED.append(signum)
    if first and not (_HELD or wait):
        raise_if_asked()


@contextlib.contextmanager
def held() -> Iterator[None]:
    """A block that a signal does not interrupt: one that arrives meanwhile is raised when
    the block ends (if no outer hold is still on)."""
    release = hold()
    try:
        yield
    except BaseException:
        release(raise_now=False)
        raise
    release()


def hold():
    """Hold a signal from now until the returned function is called, which raises one
    that came meanwhile (unless told not to). For a store write whose clean-up starts
    inside a ``try``: call it as the try's first statement, so a signal of the write, or of
    the moment after it, is raised where the clean-up catches it."""
    _HELD.append(True)

    def release(raise_now: bool = True) -> None:
        _HELD.pop()
        if raise_now and not _HELD:
            raise_if_asked()

    return release


def stop_on_signals(sigint: bool = True) -> None:
    """From now on SIGTERM (and SIGINT, unless ``sigint`` is False) stop this process,
    SIGINT even where the shell that started it in the background set it to be ignored."""
    signal.signal(signal.SIGTERM, handle)
    signal.signal(signal.SIGINT, handle if sigint else signal.SIG_IGN)


def training_steps(count: int) -> Iterator[int]:
    """1..count, for the training loop: a stop asked for meanwhile is raised between steps.
    One that comes after the last check (in the last evaluation, or once the loop has
    stopped early) is the caller's to raise: a generator's clean-up cannot raise it."""
    _HELD.append(True)
    try:
        for step in range(1, count + 1):
            raise_if_asked()
            yield step
    finally:
        _HELD.pop()
