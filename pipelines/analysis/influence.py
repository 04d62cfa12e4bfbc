"""Choice and influence (thesis §6.2.5-6.2.7): outcomes, groups, normalisation, Fisher tests.

**Outcomes** from Choice 1 and Choice 2 against the JA object (§6.2.5, Fig. 6.3):
Positive (!JA → JA), Reverse (JA → !JA), Ignore (!JA → !JA), Reinforce (JA → JA). In Control the
"JA object" is only a place (the box the robot would have cued: Box 2, on its left).

**Groups**: Control (no JA cue), JA-L (Looking at the robot when the cue was issued), JA-!L.
Looking comes from the 1.5 s window before the cue (the coders' window decision, else any
Looking frame in the window; §6.2.7) or from the estimator; see ``pipelines/analysis/inputs.py``.

**Normalisation** (§6.2.7: "normalised to control for systematic effects"): the Control group
shows that Choice 1 is not 50/50 (~60 % chose the JA box first), so raw percentages of a group
depend on how many of it *could* be moved each way. A group's normalised rates are therefore
conditional on Choice 1: Positive % = Positive / (Choice 1 = !JA), Reverse % = Reverse /
(Choice 1 = JA). Control's rates are the baseline of repeated questioning alone; ``excess`` is a
group's rate minus Control's.

**Fisher exact tests** (2×2, two-sided) on the same denominators: between two groups
[[Positive, rest of Choice 1 = !JA] per group] (likewise Reverse), and within a group Positive
against Reverse [[Positive, Choice1=!JA − Positive], [Reverse, Choice1=JA − Reverse]].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

from pipelines.analysis.stats import TestResult, fisher_exact

Outcome = Literal["Positive", "Reverse", "Ignore", "Reinforce"]
Group = Literal["Control", "JA-L", "JA-!L"]
GROUPS: tuple[Group, ...] = ("Control", "JA-L", "JA-!L")
OUTCOMES: tuple[Outcome, ...] = ("Positive", "Reverse", "Ignore", "Reinforce")


def outcome(choice1: str, choice2: str, ja_object: str) -> Outcome:
    first, second = choice1 == ja_object, choice2 == ja_object
    if not first:
        return "Positive" if second else "Ignore"
    return "Reinforce" if second else "Reverse"


def group_of(cued: bool, looking: bool | None) -> Group:
    if not cued:
        return "Control"
    if looking is None:
        raise ValueError("a JA participant needs Looking / Not Looking at the cue to be grouped")
    return "JA-L" if looking else "JA-!L"


@dataclass(frozen=True)
class InfluenceRow:
    participant: str
    condition: str
    group: Group
    choice1: str
    choice2: str
    ja_object: str
    looking_at_cue: bool | None
    outcome: Outcome


def influence_row(
    participant: str,
    condition: str,
    choice1: str,
    choice2: str,
    ja_object: str,
    cued: bool,
    looking: bool | None,
) -> InfluenceRow:
    return InfluenceRow(
        participant,
        condition,
        group_of(cued, looking),
        choice1,
        choice2,
        ja_object,
        looking if cued else None,
        outcome(choice1, choice2, ja_object),
    )


@dataclass(frozen=True)
class GroupRates:
    group: str
    n: int
    counts: dict[str, int]
    n_first_not_ja: int
    n_first_ja: int

    @property
    def positive_pct(self) -> float:
        """Positive among those whose Choice 1 was !JA (the normalised rate)."""
        return 100.0 * self.counts["Positive"] / self.n_first_not_ja if self.n_first_not_ja else math.nan

    @property
    def reverse_pct(self) -> float:
        return 100.0 * self.counts["Reverse"] / self.n_first_ja if self.n_first_ja else math.nan

    @property
    def first_ja_pct(self) -> float:
        return 100.0 * self.n_first_ja / self.n if self.n else math.nan


def group_rates(rows: Sequence[InfluenceRow], group: str) -> GroupRates:
    """``group`` is Control, JA-L, JA-!L or JA (both JA groups)."""
    members = [r for r in rows if r.group == group or (group == "JA" and r.group != "Control")]
    counts = {o: sum(r.outcome == o for r in members) for o in OUTCOMES}
    return GroupRates(
        group,
        len(members),
        counts,
        counts["Positive"] + counts["Ignore"],
        counts["Reverse"] + counts["Reinforce"],
    )


def _between(a: GroupRates, b: GroupRates, kind: str) -> TestResult:
    if kind == "Positive":
        table = [[b.counts["Positive"], b.n_first_not_ja - b.counts["Positive"]]]
        table.append([a.counts["Positive"], a.n_first_not_ja - a.counts["Positive"]])
        diff = b.positive_pct - a.positive_pct
    else:
        table = [[b.counts["Reverse"], b.n_first_ja - b.counts["Reverse"]]]
        table.append([a.counts["Reverse"], a.n_first_ja - a.counts["Reverse"]])
        diff = b.reverse_pct - a.reverse_pct
    r = fisher_exact(table, f"{kind}: {b.group} vs {a.group}")
    first = "!JA" if kind == "Positive" else "JA"
    empty = [g for g in (b, a) if (g.n_first_not_ja if kind == "Positive" else g.n_first_ja) == 0]
    if empty:  # a group nobody in which could move that way: Fisher's p would be a made-up 1
        who = " and ".join(g.group for g in empty)
        why = f"needs ≥ 1 participant with Choice 1 = {first} in each group, {who} has 0"
        return replace(r, p=math.nan, statistic=math.nan, mean_difference=math.nan, why_not=why)
    return replace(r, mean_difference=diff)


def _within(g: GroupRates) -> TestResult:
    table = [
        [g.counts["Reverse"], g.n_first_ja - g.counts["Reverse"]],
        [g.counts["Positive"], g.n_first_not_ja - g.counts["Positive"]],
    ]
    r = fisher_exact(table, f"Reverse vs Positive: {g.group}")
    if not (g.n_first_ja and g.n_first_not_ja):
        why = f"needs ≥ 1 participant with Choice 1 = JA and ≥ 1 with Choice 1 = !JA in {g.group}, has "
        why += f"{g.n_first_ja} and {g.n_first_not_ja}"
        return replace(r, p=math.nan, statistic=math.nan, why_not=why)
    return replace(r, mean_difference=g.reverse_pct - g.positive_pct)


def influence_tests(rows: Sequence[InfluenceRow]) -> list[TestResult]:
    """The Fisher tests of §6.2.7 (Fig. 6.4a-c): Positive and Reverse between Control, JA-L and
    JA-!L; Reverse against Positive within JA-L, JA-!L and JA. ``mean_difference``: the
    difference of the normalised percentages."""
    rates = {g: group_rates(rows, g) for g in (*GROUPS, "JA")}
    out = []
    for kind in ("Positive", "Reverse"):
        for a, b in (("Control", "JA-L"), ("Control", "JA-!L"), ("JA-L", "JA-!L")):
            out.append(_between(rates[a], rates[b], kind))
    out += [_within(rates[g]) for g in ("JA-L", "JA-!L", "JA")]
    return out
