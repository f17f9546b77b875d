"""The stopping rule alone: what it keeps, when it cuts the learning rate, when it stops."""

import dataclasses

import pytest

from bench.config import resolve
from bench.run.evaluation import Evaluation
from bench.run.stopping import CUT, GO_ON, STOP, StoppingRule


def scores(*accuracies, mederr=30.0):
    return [Evaluation(acc, mederr, None, None) for acc in accuracies]


def decisions(rule, evaluations):
    return [(d.action, d.keep) for d in map(rule.observe, evaluations)]


def test_a_plateau_cuts_the_rate_and_the_plateau_after_the_last_cut_stops():
    cfg = dataclasses.replace(resolve({}), patience=2, min_delta=1.0, lr_drops=1, lr=1e-3,
                              lr_drop_factor=0.1)
    rule = StoppingRule(cfg)
    # 50 is the reference; 50.5 is a new best but no gain beyond min_delta
    got = decisions(rule, scores(50.0, 50.5, 50.2, 52.0, 51.0, 51.5))
    assert got == [(GO_ON, True), (GO_ON, True), (CUT, False), (GO_ON, True), (GO_ON, False),
                   (STOP, False)]
    assert rule.cuts == 1 and rule.learning_rate == pytest.approx(1e-4)
    assert rule.best.acc30 == 52.0


def test_ties_in_acc30_are_broken_by_mederr_and_no_cuts_means_the_first_plateau_stops():
    rule = StoppingRule(dataclasses.replace(resolve({}), patience=1, lr_drops=0))
    first, better = Evaluation(60.0, 20.0, None, None), Evaluation(60.0, 15.0, None, None)
    assert decisions(rule, [first, better]) == [(GO_ON, True), (STOP, True)]


def test_a_fixed_length_run_keeps_nothing_and_never_stops():
    rule = StoppingRule(dataclasses.replace(resolve({}), select="last", patience=1))
    assert decisions(rule, scores(10.0, 9.0, 8.0, 7.0)) == [(GO_ON, False)] * 4
    assert rule.learning_rate == resolve({}).lr
