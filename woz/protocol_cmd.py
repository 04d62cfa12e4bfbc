"""``gazewoz protocol ...``: study protocols and cue libraries (list, show, check) and condition assignment."""

from __future__ import annotations

import argparse
import csv
import os
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from pipelines.cli import UserError, add_command, add_group

if TYPE_CHECKING:
    from pipelines.study.cues import CueLibrary, GateConfig
    from pipelines.study.protocol import Protocol, Stage


def register(sub: argparse._SubParsersAction) -> None:
    s = add_group(
        sub,
        "protocol",
        "study protocols and cue libraries: list, show, check, assign conditions",
        "Protocols (stages, timers, branches, conditions) and cue libraries are TOML files; see docs/protocols.md.",
    )
    add_command(s, "list", list_)
    p = add_command(s, "show", show)
    p.add_argument("target", metavar="NAME|FILE", help="built-in protocol or cue library name, or a .toml file")
    p.add_argument("--cues", metavar="NAME|FILE", help="cue library to check a protocol against (default: its own)")
    p = add_command(s, "check", check)
    p.add_argument("file", metavar="FILE", type=Path, help="protocol or cue library file (.toml)")
    p.add_argument("--cues", metavar="NAME|FILE", help="cue library to check a protocol against (default: its own)")
    p = add_command(s, "assign", assign)
    p.add_argument("target", metavar="NAME|FILE", help="built-in protocol name or protocol file")
    p.add_argument("--participants", type=int, required=True, help="number of participants")
    p.add_argument("--seed", type=int, required=True, help="random seed: the same seed gives the same table")
    p.add_argument("--block-size", type=int, default=None, help="participants per block (default: the protocol's)")
    p.add_argument("--out", type=Path, default=None, help="CSV file to write (default: print the table)")


def list_(args: argparse.Namespace) -> int:
    """List the built-in protocols and cue libraries, one line each."""
    from pipelines.study.cues import builtin_cue_libraries, load_cues
    from pipelines.study.protocol import builtin_protocols, load_protocol

    print("protocols:")
    for name in builtin_protocols():
        p = load_protocol(name)
        print(f"  {name:26} {p.description}")
        print(f"  {'':26} conditions: {', '.join(p.conditions)}; {len(p.stages)} stages")
    print("cue libraries:")
    for name in builtin_cue_libraries():
        lib = load_cues(name)
        print(f"  {name:26} {lib.description}")
        print(f"  {'':26} {len(lib.cues)} cues")
    return 0


def show(args: argparse.Namespace) -> int:
    """Show a protocol (stages, timers, cues, branches, script) or a cue library (keys, kinds).

    NAME is a built-in protocol or cue library (see: gazewoz protocol list); a path shows that file.
    For a protocol, cues marked * are issued by the console on entering the stage; the lines
    the robot speaks in each stage follow the table.
    """
    from pipelines.study.cues import builtin_cue_libraries
    from pipelines.study.protocol import builtin_protocols, protocol_cues

    target, protocols, libraries = args.target, builtin_protocols(), builtin_cue_libraries()
    if target not in protocols:
        if target in libraries:
            _show_cues(_cues(target))
            return 0
        if not (target.endswith(".toml") or "/" in target or Path(target).exists()):
            known = ", ".join([*protocols, *libraries])
            raise UserError(f"no built-in protocol or cue library '{target}' (built in: {known}; or give a file)")
        if _kind(Path(target)) == "cues":
            _show_cues(_cues(target))
            return 0
    library = _cues(args.cues) if args.cues else None
    protocol = _protocol(target, library)
    try:
        _show_protocol(protocol, library or protocol_cues(protocol))
    except ValueError as e:
        raise UserError(str(e)) from None
    return 0


def check(args: argparse.Namespace) -> int:
    """Check a protocol or cue library file: prints OK, or the first problem (exit code 2).

    A protocol is also checked against its cue library (or --cues): every cue a stage allows
    must exist there.
    """
    kind = _kind(args.file)
    if kind == "cues":
        lib = _cues(args.file)
        print(f"OK: cue library '{lib.name}', {len(lib.cues)} cues ({args.file})")
        return 0
    library = _cues(args.cues) if args.cues else None
    p = _protocol(args.file, library)
    print(f"OK: protocol '{p.name}', {len(p.stages)} stages, conditions {', '.join(p.conditions)} ({args.file})")
    return 0


def assign(args: argparse.Namespace) -> int:
    """Assign conditions to participants: seeded, counterbalanced block randomisation.

    Every complete block holds each condition equally often (for a latin_square protocol: every
    participant runs all conditions, in orders from a balanced Latin square). The same protocol,
    seed and block size always give the same table. --out writes it as CSV (participant, block,
    condition; or condition_1..k for a Latin square).
    """
    from pipelines.study.assignment import assign as assign_

    if args.participants < 1:
        raise UserError("--participants must be at least 1")
    protocol = _protocol(args.target)
    try:
        rows = assign_(protocol, args.participants, args.seed, args.block_size)
    except ValueError as e:
        raise UserError(str(e)) from None
    within = protocol.counterbalance.scheme == "latin_square"
    header = ["participant", "block"] + (
        [f"condition_{i + 1}" for i in range(len(protocol.conditions))] if within else ["condition"]
    )
    table = [[str(a.participant), str(a.block), *a.order] for a in rows]
    if args.out is None:
        _print_table(header, table)
    else:
        _write_csv(args.out, header, table)
    counts = Counter(a.condition for a in rows)
    blocks = rows[-1].block
    first = "first conditions" if within else "conditions"
    summary = ", ".join(f"{c} {counts[c]}" for c in protocol.conditions)
    dest = f" -> {args.out}" if args.out else ""
    print(f"{protocol.name}: {len(rows)} participants in {blocks} blocks, seed {args.seed}; {first}: {summary}{dest}")
    return 0


# --------------------------------------------------------------------------------------------


def _kind(path: Path) -> str:
    """ "protocol" or "cues", by the file's content; UserError if it is neither."""
    from pipelines._toml import read_toml

    try:
        data = read_toml(path)
    except ValueError as e:
        raise UserError(str(e)) from None
    if "stages" in data:
        return "protocol"
    if "cues" in data:
        return "cues"
    raise UserError(f"{path}: neither a protocol ([[stages]]) nor a cue library ([[cues]])")


def _protocol(target: str | Path, library: CueLibrary | None = None) -> Protocol:
    from pipelines.study.protocol import load_protocol

    try:
        return load_protocol(target, library)
    except ValueError as e:
        raise UserError(str(e)) from None


def _cues(target: str | Path) -> CueLibrary:
    from pipelines.study.cues import load_cues

    try:
        return load_cues(target)
    except ValueError as e:
        raise UserError(str(e)) from None


def _advance(s: Stage) -> str:
    return {"timer": "timer", "manual": "manual", "event": f"event {s.event}", "choice": f"choice {s.choice}"}[
        s.advance
    ]


def _stage_cues(s: Stage) -> str:
    own = [f"{c}*" if c in s.on_enter else c for c in dict.fromkeys((*s.cues, *s.on_enter))]
    parts = [", ".join(own)] if own else []
    for cond, cues, enter in s.by_condition:
        listed = [f"{c}*" for c in enter] + [c for c in cues if c not in enter]
        parts.append(f"{cond}: {', '.join(listed)}")
    return "; ".join(parts) or "-"


def _next(p: Protocol, s: Stage) -> str:
    rules = []
    for b in s.branches:
        when = []
        if b.conditions:
            when.append("/".join(b.conditions))
        when += [f"{name}={'/'.join(values)}" for name, values in b.choices]
        rules.append(f"{' & '.join(when)}: {b.goto}")
    default = p.following(s.id)
    return "; ".join([*rules, f"else {default}"]) if rules else default


def _show_protocol(p: Protocol, library: CueLibrary) -> None:
    print(f"{p.name}  ({p.source})")
    if p.description:
        print(p.description)
    cb = p.counterbalance
    scheme = "balanced Latin square (within subjects)" if cb.scheme == "latin_square" else "block randomisation"
    size = f", blocks of {cb.block_size}" if cb.block_size else ""
    print(f"conditions:  {', '.join(p.conditions)}  ({scheme}{size})")
    if p.choices:
        choices = "; ".join(f"{name} = {' | '.join(values)}" for name, values in p.choices)
        print(f"choices:     {choices}")
    if p.events:
        print(f"events:      {', '.join(p.events)} (besides the built-in ones)")
    print(f"always:      {', '.join(p.always_cues) or '-'}")
    print(f"cue library: {library.name}  ({library.source})")
    if p.record_from:
        print(f"recording:   from stage {p.record_from}")
    print()
    rows = [
        [
            str(i + 1),
            s.id,
            s.title,
            _advance(s),
            "-" if s.duration_s is None else f"{s.duration_s:g} s",
            _stage_cues(s),
            _next(p, s),
        ]
        for i, s in enumerate(p.stages)
    ]
    _print_table(["#", "stage", "title", "advance", "duration", "cues (* on entry)", "next"], rows)
    lines = []
    for s in p.stages:
        for c in s.all_cues():
            cue = library.get(c)
            if cue.kind == "say":
                lines.append(f"  {s.id}: [{cue.hotkey}] {cue.param('text')}")
        lines += [f"  {s.id}: {u}" for u in s.utterances]
    if lines:
        print("\nthe robot says:")
        print("\n".join(lines))


def _show_cues(lib: CueLibrary) -> None:
    print(f"{lib.name}  ({lib.source})")
    if lib.description:
        print(lib.description)
    print()
    rows = []
    for c in lib.cues:
        # a flash's rate and count mean nothing for the steady modes
        shown = [(k, v) for k, v in c.params if not (k in ("flash_hz", "flashes") and c.param("mode") != "responsive")]
        params = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in shown)
        if c.kind == "say":
            params = f'"{c.param("text")}"'
        rows.append([c.hotkey, c.name, c.kind, c.label, params])
    _print_table(["key", "cue", "kind", "label", "parameters"], rows)
    print(f"\ngated issue: {_gate(lib.gate)}")
    for c in lib.cues:
        if c.gate != lib.gate:
            print(f"  {c.name}: {_gate(c.gate)}")


def _gate(g: GateConfig) -> str:
    cond = f"P(Looking) >= {g.p_threshold:g}" if g.condition == "looking" else "in the interaction zone"
    return f"fire when {cond} for {g.hold_ms:g} ms; after {g.timeout_s:g} s: {g.fallback}"


def _print_table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for r in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip())


def _write_csv(out: Path, header: list[str], rows: list[list[str]]) -> None:
    tmp = out.with_name(f".{out.name}.partial")  # the table appears whole or not at all
    try:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(rows)
        os.replace(tmp, out)
    except OSError as e:
        raise UserError(f"{out}: cannot write: {e.strerror or e}") from None
    finally:
        tmp.unlink(missing_ok=True)
