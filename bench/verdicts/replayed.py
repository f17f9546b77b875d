"""A sweep in rounds against the rule as the code has it now: its rounds taken again on
its records (bench/verdicts/schedule.py replay), the verdicts that rest on runs that rule
would not have asked for, and the report's paragraph on it."""

from __future__ import annotations

import math

from bench.metrics import PRIMARY
from bench.verdicts.looks import planned_look_seeds, sweep_verdicts


def mark_unasked(rows: list[dict], records) -> dict | None:
    """A sweep in rounds, its rounds taken again under the rule as it is now
    (bench/verdicts/schedule.py replay): each decided contrast whose deciding pairs include runs
    that rule would not have asked for gets ``unasked`` in its Acc@30 result. Returns the
    replay with the contrasts it decides, or None for a sweep not run in rounds."""
    from bench.verdicts.rule import is_decided
    from bench.verdicts.schedule import planned_looks, replay

    plan = records.round_plan
    if not plan or records.runs.empty:
        return None
    found = replay(records)
    seed_of = dict(zip(records.runs.cell, records.runs.seed, strict=True))
    look_seeds = planned_look_seeds(plan, planned_looks(plan["first"], plan["step"],
                                                        plan["max_seeds"]))
    for row in rows:
        result = row[PRIMARY]
        if not row["planned"] or not is_decided(result["verdict"]):
            continue
        bound = look_seeds[result["look"] - 1] if result.get("look") else math.inf
        result["unasked"] = any(c in found["unasked"] and seed_of[c] < bound
                                for c in row["cells_a"] + row["cells_b"])
    _, again = sweep_verdicts(found["records"], descriptive=False)
    found["decided"] = sum(is_decided(r[PRIMARY]["verdict"]) for r in again if r["planned"])
    found["planned"] = sum(r["planned"] for r in again)
    return found


def replay_lines(found: dict | None, rows: list[dict], records
                 ) -> list[str]:
    """What the rounds would have been under the rule as the code has it now (``rows``:
    the verdict rows a report shows)."""
    if found is None:
        return []
    marked = sum(bool(r[PRIMARY].get("unasked")) for r in rows if r["planned"])
    lines = ["The same rounds taken again on these records under the rule as it is now "
             "(`bench/verdicts/schedule.py` replay: the exact power of `bench/verdicts/power.py`, "
             "one family for both verdict words): "
             + "; ".join(found["records"].rounds) + f". It decides {found['decided']} of "
             f"the {found['planned']} planned contrasts. "
             f"{len(found['unasked'])} of the {len(records.runs)} runs are ones it "
             "would not have asked for"
             + (f"; {marked} verdicts shown rest on some of them, marked † in Verdicts. "
                "They stay valid verdicts: the bound over the looks holds for any rule of "
                "which arms go on, so a look with more runs than the rule asks for is still "
                "a look at α/looks" if marked else "; no verdict shown rests on them")
             + "." + (f" It would have run {len(found['short'])} arms further than the "
                      "records go." if found["short"] else "") + "\n"]
    return lines
