"""One answer across categories: each arm against the reference arm (augmented regression)
over every category of a setting, beside the per-category verdicts.

Two numbers per arm, as rliable reports benchmarks of several tasks (Agarwal et al., 2021),
each with a stratified bootstrap interval: runs are resampled within each category, never
across, so every resample keeps the design's categories.

- **aggregate gain**: the mean over categories of the arm's mean paired difference in
  Acc@30 from the reference (pairs: the same label seed and seed);
- **probability of improvement**: the mean over categories of P(X > Y), the chance that a
  run of the arm beats a run of the reference in that category (ties count half; the
  Mann-Whitney U statistic over n·m), unpaired as rliable defines it.

rliable itself is not used: its releases need arch < 8, and those fail to import beside
the pandas this project pins. scipy's bootstrap resamples each sample it is given on its
own, which is the stratified bootstrap when each category's values are one sample.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from bench.metrics import PRIMARY
from bench.verdicts.arms import method_order, replicates

RESAMPLES = 4000
SEED = 0  # the bootstrap's: a report regenerates byte for byte
MIN_RUNS = 3  # per arm and category, for a category to count


def improvement_probability(*samples, axis=-1):
    """Mean over categories of P(X > Y) + P(X = Y)/2; ``samples`` alternate each category's
    arm and reference values (x1, y1, x2, y2, ...), along ``axis``."""
    found = []
    for x, y in zip(samples[::2], samples[1::2], strict=True):
        x, y = np.moveaxis(x, axis, -1)[..., :, None], np.moveaxis(y, axis, -1)[..., None, :]
        found.append(((x > y) + 0.5 * (x == y)).mean(axis=(-2, -1)))
    return np.mean(found, axis=0)


def mean_of_means(*samples, axis=-1):
    """The mean over categories of each category's mean."""
    return np.mean([np.mean(s, axis=axis) for s in samples], axis=0)


def interval(statistic, samples: list[np.ndarray]) -> tuple[float, float, float]:
    """The statistic and its 95% percentile interval under the stratified bootstrap."""
    found = stats.bootstrap(samples, statistic, n_resamples=RESAMPLES, vectorized=True,
                            paired=False, method="percentile", rng=np.random.default_rng(SEED))
    return (float(statistic(*samples)), float(found.confidence_interval.low),
            float(found.confidence_interval.high))


def reference_arm(arms) -> str | None:
    """Augmented regression where it ran, else plain regression, else none."""
    arms = set(arms)
    return next((a for a in ("regression [augment=light]", "regression") if a in arms), None)


def aggregate_rows(frame: pd.DataFrame, setting: str) -> list[dict]:
    """Per dataset, setting (``setting``: the column that lines categories up) and arm,
    the aggregate gain and probability of improvement over the reference arm, across the
    categories where both arms have MIN_RUNS runs; only where two or more categories do."""
    rows = []
    keys = replicates(frame)
    order = {m: i for i, m in enumerate(method_order(frame))}
    for (dataset, value), runs in frame.groupby(["dataset", setting]):
        reference = reference_arm(runs.arm)
        if reference is None:
            continue
        arms = runs.drop_duplicates("arm").sort_values(
            "method", key=lambda methods: methods.map(order), kind="stable").arm
        for arm in [a for a in arms if a != reference]:
            gains, duels, counts = [], [], []
            for _, category in runs.groupby("category", sort=False):
                a = category[category.arm == arm].set_index(keys)[PRIMARY]
                b = category[category.arm == reference].set_index(keys)[PRIMARY]
                paired = a.index.intersection(b.index)
                if min(len(a), len(b), len(paired)) < MIN_RUNS:
                    continue
                gains.append((a[paired] - b[paired]).to_numpy())
                duels += [a.to_numpy(), b.to_numpy()]
                counts.append(len(paired))
            if len(gains) >= 2:
                rows.append({"arm": arm, "reference": reference, "dataset": dataset,
                             "setting": value,
                             "categories": len(gains), "pairs": counts,
                             "gain": interval(mean_of_means, gains),
                             "probability": interval(improvement_probability, duels)})
    return rows


def aggregate_table(frame: pd.DataFrame, setting: str, setting_name: str) -> str | None:
    rows = aggregate_rows(frame, setting)
    if not rows:
        return None
    lines = [f"| Arm | Against | Dataset | {setting_name} | Categories | Pairs per category | "
             "Aggregate ΔAcc@30 [95% CI] | P(improvement) [95% CI] |",
             "|---|---|---|---:|---:|---|---:|---:|"]
    for row in rows:
        gain, chance = row["gain"], row["probability"]
        lines.append(f"| {row['arm']} | {row['reference']} | {row['dataset']} | "
                     f"{row['setting']:g} | "
                     f"{row['categories']} | {', '.join(map(str, row['pairs']))} | "
                     f"{gain[0]:+.1f} [{gain[1]:+.1f}, {gain[2]:+.1f}] | "
                     f"{chance[0]:.2f} [{chance[1]:.2f}, {chance[2]:.2f}] |")
    return "\n".join(lines) + "\n"
