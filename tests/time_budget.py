"""A wall-time budget for the whole suite, read from the clock of the machine it runs on.

Loaded by `make test` and `make test-all` (``-p tests.time_budget``). When the session
took longer than ``--time-budget`` seconds (default: $VIEWBENCH_TEST_BUDGET_S, else
DEFAULT_BUDGET_S, the five minutes `make test` should fit in on an idle machine), it says
so under pytest's list of the slowest tests (``--durations``), so the next slow test is
noticed when it is added. It is a warning, never a failure: a busy machine makes a
passing suite slower, and a passing suite must exit 0 (``--time-budget-strict`` makes it
fail, for a developer who wants the old gate). No test asserts a time.
"""

from __future__ import annotations

import os
import time

import pytest

BUDGET_VARIABLE = "VIEWBENCH_TEST_BUDGET_S"
DEFAULT_BUDGET_S = 300.0
_STARTED = pytest.StashKey[float]()
_OVER = pytest.StashKey[str]()


def pytest_addoption(parser):
    parser.addoption("--time-budget", type=float, default=None, metavar="SECONDS",
                     help=f"fail the run when the session's wall time exceeds this "
                          f"(default: ${BUDGET_VARIABLE}, else {DEFAULT_BUDGET_S:.0f}; "
                          f"0: no budget); over it, a warning")
    parser.addoption("--time-budget-strict", action="store_true",
                     help="fail a run that took longer than its time budget")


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
                               f"of {limit:.0f} s on this machine (a busy machine is slower; "
                               f"if it was idle, pytest lists the slowest tests: make them "
                               f"cheaper, or mark them slow)")
        if config.getoption("--time-budget-strict"):
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _OVER in config.stash:
        terminalreporter.write_line(config.stash[_OVER], red=True, bold=True)
