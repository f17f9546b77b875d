"""The suite's time budget (tests/time_budget.py) warns of a run that overruns it, and
fails it only when asked to (--time-budget-strict)."""

import pytest

pytest_plugins = ["pytester"]

SLOW_TEST = """
import time

def test_quick():
    pass

def test_deliberately_slow():
    time.sleep(1.5)
"""


@pytest.mark.parametrize("budget, strict, over, code", [
    (1.0, False, 1, 0), (1.0, True, 1, 1), (30.0, True, 0, 0), (0.0, True, 0, 0)])
def test_a_run_over_its_time_budget_says_so_and_fails_only_when_strict(
        pytester, budget, strict, over, code):
    pytester.makepyfile(SLOW_TEST)
    result = pytester.runpytest("-p", "tests.time_budget", f"--time-budget={budget}",
                                *(["--time-budget-strict"] if strict else []),
                                "--durations=10", "-p", "no:cacheprovider")
    assert result.ret == code
    lines = [line for line in result.outlines if line.startswith("time budget:")]
    assert len(lines) == over
    if over:
        assert "over its budget of 1 s on this machine" in lines[0]
    assert "2 passed" in result.outlines[-1]  # every test ran and passed either way
    assert any("test_deliberately_slow" in line for line in result.outlines)  # durations


def test_the_budget_comes_from_the_environment_unless_given(pytester, monkeypatch):
    pytester.makepyfile(SLOW_TEST)
    monkeypatch.setenv("VIEWBENCH_TEST_BUDGET_S", "1")
    strict = ("-p", "tests.time_budget", "--time-budget-strict", "-p", "no:cacheprovider")
    assert pytester.runpytest(*strict).ret == 1
    assert pytester.runpytest(*strict, "--time-budget=60").ret == 0
