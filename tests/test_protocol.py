"""Study protocols: the TOML format and its checks, the run state machine, condition assignment, the CLI."""

from __future__ import annotations

import csv
import itertools
import re
import tomllib
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazewoz import main
from pipelines.messages import ProtocolEvent
from pipelines.study.assignment import assign, assign_conditions, balanced_latin_square
from pipelines.study.cues import load_cues, parse_cues
from pipelines.study.protocol import EVENTS, builtin_protocols, load_protocol, parse_protocol
from pipelines.study.protocol_run import (
    advance,
    allowed_cues,
    ending_cues,
    entry_cues,
    on_event,
    record_choice,
    remaining_s,
    start,
    tick,
)

from .conftest import ROOT

T0 = 1_700_000_000_000_000_000
S = 1_000_000_000  # one second in ns

# A small valid protocol: each bad-file case below breaks one thing in it.
GOOD = """
name = "mini"
description = "two timers, a choice and a branch"
conditions = ["A", "B"]
always_cues = ["stop"]

[choices]
side = ["left", "right"]

[[stages]]
id = "one"
advance = "timer"
duration_s = 1.0
cues = ["mutual_gaze"]

[[stages]]
id = "two"
advance = "timer"
duration_s = 2.0
[stages.by_condition.B]
on_enter = ["ja_left"]
[[stages.branches]]
condition = "B"
goto = "pick"

[[stages]]
id = "wait"
advance = "event"
event = "said"

[[stages]]
id = "pick"
advance = "choice"
choice = "side"
[[stages.branches]]
choice = { side = "left" }
goto = "end"
"""


def write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def mini(tmp_path_factory: pytest.TempPathFactory):
    return load_protocol(write(tmp_path_factory.mktemp("p"), GOOD))


def kinds(events: list[ProtocolEvent]) -> list[tuple[str, str]]:
    return [(e.kind, e.value) for e in events]


# --------------------------------------------------------------------------------------------
# Built-ins


def test_every_builtin_protocol_loads_and_its_cues_exist() -> None:
    lib = load_cues("default")
    names = builtin_protocols()
    assert {"ch4-gaze", "ch5-observation", "ch6-box-choice", "ch7-passenger-info"} <= set(names)
    for name in names:
        p = load_protocol(name)
        assert p.name == name and p.description and p.source.endswith(f"{name}.toml")
        assert set(p.all_cues()) <= set(lib.names)


def test_ch4_stages_follow_the_thesis() -> None:
    p = load_protocol("ch4-gaze")
    assert [s.id for s in p.stages][:5] == ["IS", "IW", "GL", "PG", "AC"]
    assert p.stage("IW").duration_s == 2.0 and p.stage("PG").duration_s == 2.0
    assert p.next_stage("IW", "C", {}) == "AC"  # Control: no glance
    assert p.next_stage("IW", "JAR", {}) == "GL"


def test_ch4_run_in_each_condition() -> None:
    p = load_protocol("ch4-gaze")
    for cond, cue in (("JAL", "ja_left"), ("JAR", "ja_right")):
        run, ev = start(p, cond, T0, trial="P01")
        assert kinds(ev) == [("trial", "P01"), ("condition", cond), ("stage", "IS")]
        assert entry_cues(run) == ("ch4_is",)
        run, ev = on_event(run, T0 + 5 * S, "said")
        assert run.stage_id == "IW" and kinds(ev) == [("note", "event=said"), ("stage", "IW")]
        run, ev = tick(run, T0 + 6 * S)
        assert run.stage_id == "IW" and ev == [] and remaining_s(run, T0 + 6 * S) == pytest.approx(1.0)
        run, ev = tick(run, T0 + 7 * S + 10_000_000)
        assert run.stage_id == "GL" and ev[0].t_ns == T0 + 7 * S  # at the deadline, not the tick
        assert entry_cues(run) == (cue,) and cue in allowed_cues(run)
        other = "ja_right" if cue == "ja_left" else "ja_left"
        assert other not in allowed_cues(run)  # only the condition's glance is offered
        run, _ = on_event(run, T0 + 9 * S, "cue_done")
        run, _ = tick(run, T0 + 11 * S)
        assert run.stage_id == "AC"
        run, ev = record_choice(run, T0 + 12 * S, "drink", "left_object")
        assert kinds(ev) == [("choice", "drink=left_object"), ("stage", "handover")]
        run, ev = advance(run, T0 + 20 * S)
        assert run.finished and kinds(ev) == [("stage", "end")] and allowed_cues(run) == ("stop",)
    run, _ = start(p, "C", T0)
    run, _ = on_event(run, T0, "said")
    run, _ = tick(run, T0 + 2 * S)
    assert run.stage_id == "AC"


def test_ch6_control_skips_the_cue_and_ja_gets_it() -> None:
    p = load_protocol("ch6-box-choice")
    assert p.next_stage("choice1_wait", "Control", {}) == "choice2"
    assert p.next_stage("choice1_wait", "JA", {}) == "ja"
    assert p.stage("ja").on_enter == ("ja_left",)  # Box 2, on the robot's left
    assert [p.stage(s).duration_s for s in ("stage1_left_wait", "stage1_right_wait", "choice1_wait")] == [2, 2, 3]


@pytest.mark.parametrize(
    ("condition", "entry", "stage"),
    [
        ("C-Static", "C", "static"),
        ("C-Static", "NC", "responsive"),
        ("C-Responsive", "C", "responsive"),
        ("C-Responsive", "NC", "static"),
        ("C-Static", "centre", None),
        ("C-Responsive", "centre", None),
    ],
)
def test_ch7_part2_chooses_by_entry_side(condition: str, entry: str, stage: str | None) -> None:
    p = load_protocol("ch7-passenger-info-part2")
    run, _ = start(p, condition, T0)
    run, ev = record_choice(run, T0 + S, "entry", entry)
    assert run.stage_id == stage
    assert ev[-1].kind == "stage" and ev[-1].detail == "from entry by choice entry"
    if stage == "responsive":
        assert entry_cues(run) == ("pi_dynamic",)
        run, _ = on_event(run, T0 + 2 * S, "in_zone")
        assert run.stage_id == "flash" and entry_cues(run) == ("pi_responsive",)


def test_ch5_records_from_foyer_entry() -> None:
    p = load_protocol("ch5-observation")
    run, _ = start(p, "stationary", T0)
    assert run.stage_id == "wait" and p.record_from == "observe"
    run, _ = on_event(run, T0 + S, "entered")
    assert run.stage_id == "observe"
    run, _ = on_event(run, T0 + 40 * S, "left")
    assert run.finished


# --------------------------------------------------------------------------------------------
# The state machine


def test_timers_chain_at_their_own_deadlines(mini) -> None:
    run, _ = start(mini, "A", T0)
    assert remaining_s(run, T0) == 1.0 and remaining_s(run, T0 + S // 2) == 0.5
    run, ev = tick(run, T0 + 10 * S)  # a late tick passes both timers
    assert run.stage_id == "wait"
    assert [(e.value, e.t_ns, e.detail) for e in ev] == [
        ("two", T0 + S, "from one by timer"),
        ("wait", T0 + 3 * S, "from two by timer"),
    ]
    assert remaining_s(run, T0 + 10 * S) is None  # an event stage has no timer
    run, ev = tick(run, T0 + 100 * S)
    assert ev == [] and run.stage_id == "wait"  # events, not time, end it


def test_manual_advance_overrides_a_timer(mini) -> None:
    run, _ = start(mini, "A", T0)
    run, ev = advance(run, T0 + S // 10)
    assert run.stage_id == "two" and ev[0].detail == "from one by operator"
    assert remaining_s(run, T0 + S // 10) == 2.0  # the new stage's timer starts now


def test_branch_by_condition_and_by_choice(mini) -> None:
    run, _ = start(mini, "B", T0)
    run, _ = tick(run, T0 + S)
    assert run.stage_id == "two" and entry_cues(run) == ("ja_left",)
    assert allowed_cues(run) == ("stop", "ja_left")
    run, _ = tick(run, T0 + 3 * S)
    assert run.stage_id == "pick"  # B branches past "wait"
    run, ev = record_choice(run, T0 + 4 * S, "side", "left")
    assert run.finished and run.choice("side") == "left"
    run2, _ = start(mini, "A", T0)
    assert allowed_cues(run2) == ("stop", "mutual_gaze")
    run2, _ = tick(run2, T0 + 3 * S)
    assert run2.stage_id == "wait" and "ja_left" not in allowed_cues(run2)
    run2, _ = on_event(run2, T0 + 4 * S, "said")
    run2, ev = record_choice(run2, T0 + 5 * S, "side", "right")
    assert run2.finished and ev[-1].value == "end"  # no rule matched: "pick" is the last stage


def test_a_late_event_lands_in_the_stage_running_then(mini) -> None:
    run, _ = start(mini, "A", T0)
    run, ev = on_event(run, T0 + 5 * S, "said")  # no tick since the start: both timers ran out before
    assert [(e.kind, e.value, e.t_ns) for e in ev] == [
        ("stage", "two", T0 + S),
        ("stage", "wait", T0 + 3 * S),
        ("note", "event=said", T0 + 5 * S),
        ("stage", "pick", T0 + 5 * S),
    ]
    assert ev[2].detail == "stage=wait"


def test_other_events_are_noted_without_advancing(mini) -> None:
    run, _ = start(mini, "A", T0)
    run, _ = tick(run, T0 + 3 * S)
    run, ev = on_event(run, T0 + 4 * S, "entered")
    assert run.stage_id == "wait" and kinds(ev) == [("note", "event=entered")] and ev[0].detail == "stage=wait"
    with pytest.raises(ValueError, match="unknown event 'sneezed'"):
        on_event(run, T0, "sneezed")


def test_choices_are_checked_and_may_follow_the_end(mini) -> None:
    run, _ = start(mini, "A", T0)
    with pytest.raises(ValueError, match="no choice 'colour'"):
        record_choice(run, T0, "colour", "red")
    with pytest.raises(ValueError, match="'up' is not one of left, right"):
        record_choice(run, T0, "side", "up")
    with pytest.raises(ValueError, match="no condition 'Z'"):
        start(mini, "Z", T0)
    while not run.finished:
        run, _ = advance(run, T0)
    with pytest.raises(ValueError, match="already ended"):
        advance(run, T0)
    run, ev = record_choice(run, T0 + S, "side", "left")  # e.g. from the survey afterwards
    assert kinds(ev) == [("choice", "side=left")] and ev[0].detail == "stage=end"


def test_events_are_valid_messages(mini) -> None:
    run, ev = start(mini, "B", T0, trial="7")
    run, ev2 = tick(run, T0 + 5 * S)
    for e in ev + ev2:
        assert isinstance(e, ProtocolEvent) and ProtocolEvent.from_dict(e.to_dict()) == e


OPS = st.lists(
    st.tuples(
        st.integers(0, 4 * S),
        st.sampled_from(["tick", "advance", "event", "choice"]),
        st.integers(0, 100),
    ),
    max_size=40,
)


@settings(max_examples=100, deadline=None)
@given(name=st.sampled_from(sorted(builtin_protocols())), pick=st.integers(0, 100), ops=OPS)
def test_any_operator_sequence_keeps_the_record_consistent(name: str, pick: int, ops: list) -> None:
    p = load_protocol(name)
    library = set(load_cues("default").names)
    run, events = start(p, p.conditions[pick % len(p.conditions)], T0)
    t = T0
    for dt, op, k in ops:
        t += dt
        if op == "tick":
            run, ev = tick(run, t)
        elif op == "advance":
            if run.finished:
                with pytest.raises(ValueError, match="already ended"):
                    advance(run, t)
                continue
            run, ev = advance(run, t)
        elif op == "event":
            run, ev = on_event(run, t, EVENTS[k % len(EVENTS)])
        elif p.choices:
            cname, values = p.choices[k % len(p.choices)]
            run, ev = record_choice(run, t, cname, values[k % len(values)])
        else:
            continue
        events += ev
        assert set(allowed_cues(run)) <= library and set(entry_cues(run)) <= set(allowed_cues(run))
        left = remaining_s(run, t)
        assert left is None or left >= 0
    times = [e.t_ns for e in events]
    assert times == sorted(times) and all(T0 <= x <= t for x in times)
    stages = [e.value for e in events if e.kind == "stage"]
    assert stages[0] == p.stages[0].id and all(v == "end" or p.stage(v) for v in stages)
    assert ("end" in stages) == run.finished and (not run.finished or stages[-1] == "end")
    if not run.finished:
        assert run.stage_id == stages[-1]


# --------------------------------------------------------------------------------------------
# Bad files

BAD = [
    ('conditions = ["A", "B"]', 'conditions = ["A", "B"]\ncolour = "red"', "unknown key 'colour'"),
    (
        'id = "one"\nadvance = "timer"',
        'id = "one"\nadvanse = "x"\nadvance = "timer"',
        "stage 'one': unknown key 'advanse'",
    ),
    ("duration_s = 1.0", 'duration_s = "1 s"', "stage 'one': 'duration_s' must be a number, got a string"),
    ("duration_s = 1.0", "duration_s = -1.0", "duration_s must be > 0"),
    ("duration_s = 1.0\n", "", "stage 'one': advance = 'timer' needs duration_s"),
    ('goto = "pick"', 'goto = "pik"', "goes to unknown stage 'pik'"),
    ('condition = "B"', 'condition = "Q"', "unknown condition 'Q'"),
    ('cues = ["mutual_gaze"]', 'cues = ["wave"]', "stage 'one': cue 'wave' is not in cue library 'default'"),
    ('always_cues = ["stop"]', 'always_cues = ["halt"]', "always_cues: cue 'halt'"),
    ('event = "said"', 'event = "sneezed"', "unknown event 'sneezed'"),
    ('choice = "side"', 'choice = "colour"', "choice 'colour' is not declared"),
    ('choice = { side = "left" }', 'choice = { side = "up" }', "choice 'side' has no value 'up'"),
    ('id = "two"', 'id = "one"', "stage id 'one' is used twice"),
    (
        'choice = "side"\n[[stages.branches]]',
        'choice = "side"\nnext = "end"\n[[stages.branches]]\ngoto = "end"\nchoice = { side = "left" }\n'
        '[[stages]]\nid = "orphan"\nadvance = "manual"\n[[stages.branches]]',
        "stage 'orphan' can never be reached",
    ),
    ('advance = "choice"', 'advance = "later"', "advance must be one of"),
    ('id = "wait"', 'id = "end"', "not a valid stage id ('end' is reserved)"),
    ('name = "mini"', "name = 3", "'name' must be a string, got an integer"),
    ('conditions = ["A", "B"]', "conditions = []", "no conditions"),
    ('conditions = ["A", "B"]', 'conditions = ["A", "A"]', "conditions repeat"),
    ('always_cues = ["stop"]', 'always_cues = ["stop"]\ncue_library = "nope"', "no built-in cue library 'nope'"),
    ('always_cues = ["stop"]', 'always_cues = ["stop"]\nrecord_from = "zzz"', "record_from: no stage 'zzz'"),
    ('[choices]\nside = ["left", "right"]', '[choices]\nside = ["left", "left"]', "'side' needs distinct values"),
    ("[choices]", '[counterbalance]\nscheme = "random"\n[choices]', "scheme must be one of block"),
    ('name = "mini"', "= broken", "not valid TOML"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD, ids=[b[2][:40] for b in BAD])
def test_bad_protocol_files_name_the_file_and_the_problem(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1), "broken-protocol.toml")
    with pytest.raises(ValueError) as err:
        load_protocol(path)
    text = str(err.value)
    assert text.startswith(str(path)) and message in text and "\n" not in text, text


def test_a_protocol_may_use_its_own_cue_library(tmp_path: Path) -> None:
    write(tmp_path, 'name = "mine"\n[[cues]]\nname = "wave"\nlabel = "Wave"\nhotkey = "w"\nkind = "stop"\n', "c.toml")
    text = GOOD.replace('cues = ["mutual_gaze"]', 'cues = ["wave"]').replace('always_cues = ["stop"]', "")
    text = text.replace('on_enter = ["ja_left"]', 'on_enter = ["wave"]')
    p = load_protocol(
        write(tmp_path, text.replace('conditions = ["A", "B"]', 'conditions = ["A", "B"]\ncue_library = "c.toml"'))
    )
    assert p.stage("one").cues == ("wave",)
    with pytest.raises(ValueError, match="cue 'wave' is not in cue library 'default'"):
        load_protocol(write(tmp_path, text, "q.toml"))  # against the default library it fails
    with pytest.raises(ValueError, match="no built-in protocol 'ch9'"):
        load_protocol("ch9")
    with pytest.raises(ValueError, match="cannot read"):
        load_protocol(tmp_path / "missing.toml")


def test_declared_events_extend_the_builtin_ones(tmp_path: Path) -> None:
    text = GOOD.replace('event = "said"', 'event = "door_opened"')
    with pytest.raises(ValueError, match="unknown event 'door_opened'"):
        load_protocol(write(tmp_path, text))
    p = load_protocol(
        write(tmp_path, text.replace('always_cues = ["stop"]', 'always_cues = ["stop"]\nevents = ["door_opened"]'))
    )
    run, _ = start(p, "A", T0)
    run, _ = tick(run, T0 + 3 * S)
    run, _ = on_event(run, T0 + 4 * S, "door_opened")
    assert run.stage_id == "pick"
    assert "said" in EVENTS


# --------------------------------------------------------------------------------------------
# Assignment


@settings(max_examples=150, deadline=None)
@given(
    k=st.integers(1, 5),
    multiple=st.integers(1, 3),
    n=st.integers(0, 60),
    seed=st.integers(0, 2**32 - 1),
)
def test_block_randomisation_is_balanced_in_every_block(k: int, multiple: int, n: int, seed: int) -> None:
    conds = [f"c{i}" for i in range(k)]
    rows = assign_conditions(conds, n, seed, block_size=k * multiple)
    assert [a.participant for a in rows] == list(range(1, n + 1))
    assert rows == assign_conditions(conds, n, seed, block_size=k * multiple)  # deterministic
    for block, members in itertools.groupby(rows, key=lambda a: a.block):
        got = Counter(a.condition for a in members)
        if sum(got.values()) == k * multiple:
            assert got == dict.fromkeys(conds, multiple), (block, got)
        else:  # only the last block may be incomplete, and never has a condition too often
            assert block == rows[-1].block and max(got.values()) <= multiple
    assert [a.block for a in rows] == sorted(a.block for a in rows)


def test_seeds_change_the_table_but_not_the_balance() -> None:
    a = assign_conditions(["JA", "Control"], 40, seed=1, block_size=4)
    b = assign_conditions(["JA", "Control"], 40, seed=2, block_size=4)
    assert [x.condition for x in a] != [x.condition for x in b]
    assert Counter(x.condition for x in a) == Counter(x.condition for x in b) == {"JA": 20, "Control": 20}
    with pytest.raises(ValueError, match="not a multiple of the 2 conditions"):
        assign_conditions(["JA", "Control"], 4, 0, block_size=3)


@pytest.mark.parametrize("n", range(1, 8))
def test_balanced_latin_square(n: int) -> None:
    rows = balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for start_row in range(0, len(rows), n):  # each square: a Latin square
        square = rows[start_row : start_row + n]
        assert all(sorted(r) == list(range(n)) for r in square)
        assert all(sorted(col) == list(range(n)) for col in zip(*square, strict=True))
    pairs = Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    if n > 1:  # carry-over balance: every ordered pair follows equally often
        assert len(pairs) == n * (n - 1) and len(set(pairs.values())) == 1


def test_latin_square_assignment_gives_every_block_every_order() -> None:
    conds = ["Static", "Dynamic", "Responsive"]
    rows = assign_conditions(conds, 12, seed=5, latin_square=True)
    assert all(sorted(a.order) == sorted(conds) for a in rows)
    for _block, members in itertools.groupby(rows, key=lambda a: a.block):
        orders = [a.order for a in members]
        assert len(orders) == 6 and len(set(orders)) == 6  # the 6 rows of the odd-n square, once each
        for pos in range(3):
            assert Counter(o[pos] for o in orders) == dict.fromkeys(conds, 2)


def test_assign_uses_the_protocols_scheme(tmp_path: Path) -> None:
    text = GOOD.replace("[choices]", '[counterbalance]\nscheme = "latin_square"\n[choices]')
    p = load_protocol(write(tmp_path, text))
    rows = assign(p, 4, seed=0)
    assert {a.order for a in rows} == {("A", "B"), ("B", "A")} and len(rows) == 4


# --------------------------------------------------------------------------------------------
# CLI


def test_cli_list_and_show(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["protocol", "list"]) == 0
    out = capsys.readouterr().out
    assert "ch4-gaze" in out and "ch7-passenger-info" in out and "default" in out and "17 cues" in out
    assert main(["protocol", "show", "ch4-gaze"]) == 0
    out = capsys.readouterr().out
    assert "IW" in out and "2 s" in out and "C: AC; else GL" in out and "JAL: ja_left*" in out
    assert "Please point at the drink you would like" in out  # the script, from the say cues
    assert main(["protocol", "show", "default"]) == 0
    out = capsys.readouterr().out
    assert "ja_left" in out and "lower_deg=25" in out and "P(Looking) >= 0.8 for 300 ms" in out


def test_cli_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write(tmp_path, GOOD)
    assert main(["protocol", "check", str(good)]) == 0
    assert capsys.readouterr().out.startswith("OK: protocol 'mini', 4 stages")
    cues = Path(load_cues("default").source)
    assert main(["protocol", "check", str(cues)]) == 0
    assert "OK: cue library 'default', 17 cues" in capsys.readouterr().out
    bad = write(tmp_path, GOOD.replace('goto = "pick"', 'goto = "nowhere"'), "bad.toml")
    assert main(["protocol", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "unknown stage 'nowhere'" in err[0]
    neither = write(tmp_path, 'title = "hello"\n', "neither.toml")
    assert main(["protocol", "check", str(neither)]) == 2
    assert "neither a protocol" in capsys.readouterr().err
    assert main(["protocol", "check", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["protocol", "show", "no-such-thing"]) == 2
    assert "no built-in protocol or cue library 'no-such-thing'" in capsys.readouterr().err


def test_cli_assign(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "table.csv"
    args = ["protocol", "assign", "ch6-box-choice", "--participants", "10", "--seed", "4", "--block-size", "4"]
    assert main([*args, "--out", str(out)]) == 0
    assert "10 participants in 3 blocks, seed 4" in capsys.readouterr().out
    with open(out, newline="") as f:
        table = list(csv.DictReader(f))
    assert list(table[0]) == ["participant", "block", "condition"] and len(table) == 10
    expected = assign(load_protocol("ch6-box-choice"), 10, 4, 4)
    assert [r["condition"] for r in table] == [a.condition for a in expected]
    assert main(args) == 0  # printed: the same table
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].split() == ["participant", "block", "condition"]
    assert [line.split()[2] for line in printed[1:11]] == [a.condition for a in expected]
    assert main([*args[:3], "--participants", "0", "--seed", "1"]) == 2
    assert "at least 1" in capsys.readouterr().err
    assert main([*args[:5], "--seed", "1", "--block-size", "3"]) == 2
    assert "not a multiple" in capsys.readouterr().err
    assert not list(tmp_path.glob(".*partial"))


def test_the_examples_in_the_docs_are_valid() -> None:
    blocks = re.findall(r"```toml\n(.*?)```", (ROOT / "docs" / "protocols.md").read_text(), re.S)
    full = [tomllib.loads(b) for b in blocks if b.startswith("name = ")]
    assert len(full) == 2
    protocol = parse_protocol(full[0], "docs/protocols.md")
    assert [s.id for s in protocol.stages] == [s.id for s in load_protocol("ch4-gaze").stages]
    assert parse_cues(full[1], "docs/protocols.md").get("ja_left").gate.fallback == "look"


def test_only_a_stages_own_cue_may_end_it() -> None:
    """A stage waiting for ``cue_done`` ends on its entry cue, never on an always-allowed one."""
    p = load_protocol("ch6-box-choice")
    run, _ = start(p, "JA", T0)
    for sid in ("settle", "face", "stage1_left", "stage1_left_wait", "stage1_right", "stage1_right_wait"):
        run, _ = advance(run, T0 + S)
        assert run.stage_id == sid
    run, _ = advance(run, T0 + S)
    run, _ = advance(run, T0 + S)
    run, ev = advance(run, T0 + S, "skip (test)")
    assert run.stage_id == "ja" and ev[-1].detail == "from choice1_wait by skip (test)"
    assert ending_cues(run) == ("ja_left",) and "stop" in allowed_cues(run)
    ch4 = load_protocol("ch4-gaze")
    gl = start(ch4, "JAR", T0)[0]
    gl = advance(advance(gl, T0)[0], T0)[0]
    assert gl.stage_id == "GL" and ending_cues(gl) == ("ja_right",)


def test_a_paused_run_holds_its_stage_and_its_timer(mini) -> None:
    from pipelines.study.protocol_run import pause, resume

    run, _ = start(mini, "A", T0)
    run, ev = pause(run, T0 + S // 2)  # half of stage one's 1 s timer gone
    assert run.paused and kinds(ev) == [("note", "paused")] and ev[0].detail == "stage=one"
    run, ev = tick(run, T0 + 10 * S)
    assert run.stage_id == "one" and ev == [] and remaining_s(run, T0 + 10 * S) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="paused"):
        advance(run, T0 + 10 * S)
    with pytest.raises(ValueError, match="already paused"):
        pause(run, T0 + 10 * S)
    run, ev = resume(run, T0 + 10 * S)
    assert not run.paused and ev[0].value == "resumed" and "paused 9.5 s" in ev[0].detail
    run, ev = tick(run, T0 + 10 * S + S // 2 - 1)
    assert run.stage_id == "one"  # what was left of the timer, no less
    run, ev = tick(run, T0 + 10 * S + S // 2)
    assert run.stage_id == "two" and ev[0].t_ns == T0 + 10 * S + S // 2
    # events and choices while paused are noted, and move nothing
    run, _ = advance(run, T0 + 11 * S)
    assert run.stage_id == "wait"
    run, _ = pause(run, T0 + 12 * S)
    run, ev = on_event(run, T0 + 13 * S, "said")
    assert run.stage_id == "wait" and ev[-1].detail == "stage=wait; paused"
    run, _ = resume(run, T0 + 14 * S)
    run, _ = on_event(run, T0 + 15 * S, "said")
    assert run.stage_id == "pick"
    with pytest.raises(ValueError, match="not paused"):
        resume(run, T0 + 16 * S)
