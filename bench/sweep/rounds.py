"""`bench sweep PRESET --until-decided`: seeds added in rounds until each contrast is decided.

The first round runs every arm at ``first`` seeds (at least the 5 a verdict takes). After
each round the verdict engine looks at the runs: an arm gets more seeds only while one of
its planned contrasts is undecided and could still be decided within ``max_seeds`` pairs
(bench plan's pairs for a δ difference or for equivalence). The next round adds ``step``
seeds to those arms, until none is left or ``max_seeds`` is reached. Each look tests at
α/looks, the looks this plan allows (bench/verdicts/rule.py), so looking after every
round does not raise the chance of a false verdict above α. Rerunning the same command
resumes: finished cells are skipped and the same looks give the same decisions, since a
look sees only the seeds its round ran, never the later ones a stopped round left behind.
The rule itself, on records alone, is bench/verdicts/schedule.py; this module runs it on the
store.
"""

from __future__ import annotations

import json

from bench import tracking
from bench.config import RunConfig
from bench.errors import ConfigError
from bench.sweep.cells import cell_id
from bench.sweep.executors import execute
from bench.verdicts.schedule import look_at, planned_looks, take_rounds


def check_rounds(seeds: int | None, step: int, max_seeds: int) -> int:
    """The seeds of the first round (--seeds, else the fewest pairs a verdict takes), once
    the rounds' settings are checked."""
    from bench.verdicts.stats import VERDICT_MIN_N

    first = VERDICT_MIN_N if seeds is None else seeds
    if not VERDICT_MIN_N <= first <= max_seeds:
        raise ConfigError(f"--until-decided needs {VERDICT_MIN_N} <= --seeds (the first "
                          f"round, default {VERDICT_MIN_N}) <= --max-seeds, got {first} and "
                          f"{max_seeds}")
    if step < 1:
        raise ConfigError(f"--round must be >= 1 seed, got {step}")
    return first


def arm_of(cfg: RunConfig) -> str:
    """An arm: a cell without its seeds (every seed of one setting of one method)."""
    return cell_id(cfg, without=("seed", "label_seed"))


def run_in_rounds(cells: list[RunConfig], store, executor, parallel: str, reuse: bool,
                  first: int, step: int, max_seeds: int) -> tuple[int, dict, list[str]]:
    """Run ``cells`` (every arm at every seed up to ``max_seeds``) in rounds; returns the
    cells run, each run cell's status and one line per round."""
    from bench.report.stored import store_records

    store.store.set_tag(store.parent, tracking.LOOKS_TAG,
                        str(planned_looks(first, step, max_seeds)))
    store.store.set_tag(store.parent, tracking.ROUND_PLAN_TAG, json.dumps(
        {"first": first, "step": step, "max_seeds": max_seeds}))
    by_id = {cell_id(c): c for c in cells}
    ran, status = 0, {}

    def run_then_look(batch: list[str], seeds: int) -> list[dict]:
        nonlocal ran, status
        done, found = execute([by_id[c] for c in batch], store, executor, parallel, reuse)
        ran, status = ran + done, {**status, **found}
        return look_at(store_records(store.store, store.experiment, store.sweep), seeds,
                       max_seeds)

    def record(log: list[str]) -> None:
        store.store.set_tag(store.parent, tracking.ROUNDS_TAG, "\n".join(log))

    log = take_rounds({c: arm_of(cfg) for c, cfg in by_id.items()},
                      {c: cfg.seed for c, cfg in by_id.items()}, first, step, max_seeds,
                      run_then_look, record)
    return ran, status, log
