"""The suite's time budget (tests/time_budget.py) fails a run that overruns it."""

import pytest

pytest_plugins = ["pytester"]

SLOW_TEST = """
import time

def test_quick():
    pass

def test_deliberately_slow():
    time.sleep(1.5)
"""


@pytest.mark.parametrize("budget, code", [(1.0, 1), (30.0, 0), (0.0, 0)])
def test_a_run_over_its_time_budget_fails_and_says_so(pytester, budget, code):
    pytester.makepyfile(SLOW_TEST)
    result = pytester.runpytest("-p", "tests.time_budget", f"--time-budget={budget}",
                                "--durations=10", "-p", "no:cacheprovider")
    assert result.ret == code
    over = [line for line in result.outlines if line.startswith("time budget:")]
    assert len(over) == code
    if code:
        assert "over its budget of 1 s on this machine" in over[0]
    assert "2 passed" in result.outlines[-1]  # every test ran and passed either way
    assert any("test_deliberately_slow" in line for line in result.outlines)  # durations


def test_the_budget_comes_from_the_environment_unless_given(pytester, monkeypatch):
    pytester.makepyfile(SLOW_TEST)
    monkeypatch.setenv("VIEWBENCH_TEST_BUDGET_S", "1")
    assert pytester.runpytest("-p", "tests.time_budget", "-p", "no:cacheprovider").ret == 1
    assert pytester.runpytest("-p", "tests.time_budget", "--time-budget=60",
                              "-p", "no:cacheprovider").ret == 0
