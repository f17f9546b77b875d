"""A wall-time budget for the whole suite, read from the clock of the machine it runs on.

Loaded by `make test` and `make test-all` (``-p tests.time_budget``). When the session
took longer than ``--time-budget`` seconds (default: $VIEWBENCH_TEST_BUDGET_S, else
DEFAULT_BUDGET_S, the ten minutes `make test` must fit in), the run fails after the tests
have run and says so under pytest's list of the slowest tests (``--durations``), so the
next slow test is noticed when it is added. No test asserts a time: a loaded machine
makes the whole suite slower, and this is the one place where that is judged.
"""

from __future__ import annotations

import os
import time

import pytest

BUDGET_VARIABLE = "VIEWBENCH_TEST_BUDGET_S"
DEFAULT_BUDGET_S = 600.0
_STARTED = pytest.StashKey[float]()
_OVER = pytest.StashKey[str]()


def pytest_addoption(parser):
    parser.addoption("--time-budget", type=float, default=None, metavar="SECONDS",
                     help=f"fail the run when the session's wall time exceeds this "
                          f"(default: ${BUDGET_VARIABLE}, else {DEFAULT_BUDGET_S:.0f}; "
                          f"0: no budget)")


def budget(config) -> float:
    given = config.getoption("--time-budget")
    if given is not None:
        return given
    return float(os.environ.get(BUDGET_VARIABLE) or DEFAULT_BUDGET_S)


def _is_worker(config) -> bool:  # an xdist worker: the controller judges the whole run
    return hasattr(config, "workerinput")


def pytest_sessionstart(session):
    session.config.stash[_STARTED] = time.monotonic()


@pytest.hookimpl(tryfirst=True)
def pytest_sessionfinish(session, exitstatus):
    config = session.config
    limit = budget(config)
    if _is_worker(config) or limit <= 0 or exitstatus not in (0, 1):
        return
    wall = time.monotonic() - config.stash[_STARTED]
    if wall > limit:
        config.stash[_OVER] = (f"time budget: the suite took {wall:.0f} s, over its budget "
                               f"of {limit:.0f} s on this machine (pytest lists the slowest "
                               f"tests: make them cheaper, or mark them slow)")
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _OVER in config.stash:
        terminalreporter.write_line(config.stash[_OVER], red=True, bold=True)
