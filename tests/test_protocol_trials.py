"""The wizard's trial controls in the protocol's state machine: restart a stage, back one stage,
pause and resume among them, and the script of stages ahead (``pipelines.study.protocol_run``)."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.messages import ProtocolEvent
from pipelines.study.protocol import EVENTS, builtin_protocols, load_protocol
from pipelines.study.protocol_run import (
    ProtocolRun,
    advance,
    back,
    on_event,
    pause,
    record_choice,
    remaining_s,
    restart_stage,
    resume,
    stage_elapsed_s,
    stages_ahead,
    start,
    tick,
)

from .test_protocol import GOOD, T0, S, kinds, write


@pytest.fixture(scope="module")
def mini(tmp_path_factory: pytest.TempPathFactory):
    return load_protocol(write(tmp_path_factory.mktemp("p"), GOOD))


def test_restart_enters_the_stage_again_with_a_full_timer(mini) -> None:
    run, _ = start(mini, "A", T0)
    run, ev = restart_stage(run, T0 + S // 2)  # half of stage one's 1 s gone
    assert run.stage_id == "one" and kinds(ev) == [("stage", "one")] and ev[0].detail == "from one by restart"
    assert remaining_s(run, T0 + S // 2) == pytest.approx(1.0)
    run, _ = tick(run, T0 + S // 2 + S - 1)
    assert run.stage_id == "one"  # the timer counts from the restart
    run, ev = tick(run, T0 + S // 2 + S)
    assert run.stage_id == "two" and run.history == ("one",)


def test_restart_of_a_paused_stage_resumes_it_from_its_start(mini) -> None:
    run, _ = start(mini, "A", T0)
    run, _ = pause(run, T0 + S // 4)
    run, ev = restart_stage(run, T0 + 5 * S)
    assert not run.paused and kinds(ev) == [("note", "resumed"), ("stage", "one")]
    assert ev[0].detail == "stage=one; paused 4.8 s; by restart"
    assert stage_elapsed_s(run, T0 + 5 * S) == 0.0 and remaining_s(run, T0 + 5 * S) == pytest.approx(1.0)


def test_back_returns_along_the_path_taken_not_the_file_order(mini) -> None:
    run, _ = start(mini, "B", T0)  # B: one -> two -> pick (a branch skips "wait")
    with pytest.raises(ValueError, match="no stage before one"):
        back(run, T0)
    run, _ = tick(run, T0 + 3 * S)
    assert run.stage_id == "pick" and run.history == ("one", "two")
    run, ev = back(run, T0 + 4 * S)
    assert run.stage_id == "two" and run.history == ("one",) and ev[-1].detail == "from pick by back"
    assert remaining_s(run, T0 + 4 * S) == pytest.approx(2.0)
    run, _ = back(run, T0 + 4 * S)
    assert run.stage_id == "one" and run.history == ()


def test_back_after_the_end_returns_to_the_last_stage_and_restart_there_is_refused(mini) -> None:
    run, _ = start(mini, "B", T0)
    run, _ = tick(run, T0 + 3 * S)
    run, _ = record_choice(run, T0 + 4 * S, "side", "left")  # pick -> end
    assert run.finished
    with pytest.raises(ValueError, match="nothing to restart"):
        restart_stage(run, T0 + 5 * S)
    run, ev = back(run, T0 + 5 * S)
    assert run.stage_id == "pick" and not run.finished and ev[-1].detail == "from end by back"
    assert run.choice("side") == "left"  # choices stay; a new one would count instead


def test_back_runs_out_the_timers_due_first(mini) -> None:
    run, _ = start(mini, "A", T0)
    run, ev = back(run, T0 + S)  # stage one's timer ran out at T0 + S: back from two is back to one
    assert [(e.value, e.detail) for e in ev] == [("two", "from one by timer"), ("one", "from two by back")]


def test_stages_ahead_follow_condition_and_choices(mini) -> None:
    assert stages_ahead(mini, "A", {}, "one") == ("one", "two", "wait", "pick")
    assert stages_ahead(mini, "B", {}, "one") == ("one", "two", "pick")
    assert stages_ahead(mini, "A", {}, "one", n=2) == ("one", "two")
    assert stages_ahead(mini, "A", {}, None) == ()


def test_stages_ahead_stop_at_a_loop(tmp_path: Path) -> None:
    text = GOOD.replace('id = "wait"\nadvance = "event"', 'id = "wait"\nnext = "one"\nadvance = "event"')
    p = load_protocol(write(tmp_path, text))
    assert stages_ahead(p, "A", {}, "one") == ("one", "two", "wait")


# --------------------------------------------------------------------------------------------
# Any sequence of the wizard's and the world's actions

ACTIONS = ("tick", "advance", "event", "choice", "pause", "resume", "restart", "back")
STEPS = st.lists(
    st.tuples(st.integers(0, 3 * S), st.sampled_from(ACTIONS), st.integers(0, 100)),
    max_size=50,
)


def _act(run: ProtocolRun, t: int, action: str, k: int) -> tuple[ProtocolRun, list[ProtocolEvent]]:
    p = run.protocol
    if action == "tick":
        return tick(run, t)
    if action == "advance":
        return advance(run, t)
    if action == "event":
        return on_event(run, t, EVENTS[k % len(EVENTS)])
    if action == "choice":
        if not p.choices:
            return run, []
        name, values = p.choices[k % len(p.choices)]
        return record_choice(run, t, name, values[k % len(values)])
    return {"pause": pause, "resume": resume, "restart": restart_stage, "back": back}[action](run, t)


def _running_since_entry(events: list[ProtocolEvent], t: int) -> float:
    """From the record alone: seconds run in the current stage by ``t`` (pauses taken out)."""
    entered = max(i for i, e in enumerate(events) if e.kind == "stage")
    since, paused_at, total = events[entered].t_ns, None, 0
    for e in events[entered + 1 :]:
        if (e.kind, e.value) == ("note", "paused"):
            total, paused_at = total + e.t_ns - since, e.t_ns
        elif (e.kind, e.value) == ("note", "resumed") and paused_at is not None:
            since, paused_at = e.t_ns, None
    return (total + (t - since if paused_at is None else 0)) / 1e9


def _path(events: list[ProtocolEvent]) -> tuple[str, ...]:
    """From the record alone: the stages left on the way to the current one (Back pops one)."""
    path: list[str] = []
    for e in events:
        if e.kind != "stage" or e.detail == "start" or e.detail.endswith(" by restart"):
            continue
        if e.detail.endswith(" by back"):
            path.pop()
        else:
            path.append(e.detail.split()[1])  # "from <stage> by ..."
    return tuple(path)


@settings(max_examples=150, deadline=None)
@given(name=st.sampled_from(sorted(builtin_protocols())), pick=st.integers(0, 100), steps=STEPS)
def test_any_sequence_of_actions_keeps_the_run_valid_and_paused_time_never_counts(
    name: str, pick: int, steps: list
) -> None:
    p = load_protocol(name)
    ids = {s.id for s in p.stages}
    run, events = start(p, p.conditions[pick % len(p.conditions)], T0)
    t = T0
    for dt, action, k in steps:
        t += dt
        try:
            new, ev = _act(run, t, action, k)
        except ValueError:
            continue  # refused: the run is unchanged (it is immutable)
        run, events = new, events + ev
        assert run.stage_id is None or run.stage_id in ids
        assert set(run.history) <= ids and (run.history or run.stage_id == p.stages[0].id)
        assert run.history == _path(events)
        assert not (run.paused and run.finished)
        assert run.paused_since_ns is None or run.paused_since_ns <= t
        assert run.stage_started_ns <= t
        if not run.finished:
            # the time in a stage, as the run counts it and as the record says it: the same
            assert stage_elapsed_s(run, t) == pytest.approx(_running_since_entry(events, t), abs=1e-9)
            left = remaining_s(run, t)
            duration = run.stage.duration_s if run.stage else None
            assert left is None or 0 <= left <= duration  # type: ignore[operator]
    times = [e.t_ns for e in events]
    assert times == sorted(times) and all(T0 <= x <= t for x in times)
    stages = [e.value for e in events if e.kind == "stage"]
    assert run.finished == (stages[-1] == "end") and (run.finished or run.stage_id == stages[-1])
    pauses = [e.value for e in events if e.value in ("paused", "resumed") and e.kind == "note"]
    assert all(a != b for a, b in itertools.pairwise(pauses))  # they alternate
