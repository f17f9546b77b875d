"""The stopping rule every method gets: keep the best state, cut the learning rate on a
validation plateau, stop on the plateau after the last cut.

A *plateau* is ``patience`` evaluations in a row in which validation Acc@30 has not risen
more than ``min_delta`` points above its level at the last reset; gains of a fraction of a
point are noise on a small validation split, and counting them as progress kept slowly
creeping runs going to the step cap. A plateau multiplies the learning rate by
``lr_drop_factor``; the plateau after the ``lr_drops``-th cut ends training. With
``select = "last"`` the rule never acts: validation is watched, the last state is tested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bench.config import RunConfig

GO_ON, CUT, STOP = "go_on", "cut", "stop"


@dataclass(frozen=True)
class Decision:
    action: str  # GO_ON, CUT (the learning rate was cut) or STOP
    keep: bool  # this evaluation is the best so far: keep the method's state


class StoppingRule:
    """Told each validation evaluation in turn, says what the loop does next."""

    def __init__(self, cfg: RunConfig):
        self.patience, self.min_delta = cfg.patience, cfg.min_delta
        self.lr_drops, self.lr_drop_factor = cfg.lr_drops, cfg.lr_drop_factor
        self.acts = cfg.select == "best"
        self.learning_rate, self.cuts = cfg.lr, 0
        self.best = None  # the best evaluation so far
        self.reference, self.bad = -math.inf, 0

    def observe(self, evaluation) -> Decision:
        """``evaluation`` has acc30 and better_than (bench.run.evaluation.Evaluation)."""
        if not self.acts:
            return Decision(GO_ON, keep=False)
        keep = evaluation.better_than(self.best)
        if keep:
            self.best = evaluation
        if evaluation.acc30 > self.reference + self.min_delta:
            self.reference, self.bad = evaluation.acc30, 0
        else:
            self.bad += 1
        if self.bad < self.patience:
            return Decision(GO_ON, keep)
        if self.cuts < self.lr_drops:
            self.cuts, self.bad = self.cuts + 1, 0
            self.learning_rate *= self.lr_drop_factor
            return Decision(CUT, keep)
        return Decision(STOP, keep)
