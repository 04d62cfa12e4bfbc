"""Run every benchmark of gazewoz at a short size and print one table.

    python -m benchmarks [--quick] [--markdown] [--only NAME...] [--skip NAME...]

Each figure stands next to what it is compared with, measured side by side in the same run
(the bare deprojection of the same frames, scikit-learn on the same model and inputs, the raw
mcap library on the same file, the same batch on one worker), with their ratio. The machine
(CPU, cores, memory, Python, OS, load) is described above the table: the figures depend on it.
The whole suite takes a few minutes (--quick: smaller sizes, and leaves the console out); each
benchmark's own script (``python benchmarks/bench_X.py``) measures more, at full size.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._common import Row, machine

Bench = Callable[[bool], list[Row]]


def _read(quick: bool) -> list[Row]:
    from benchmarks import bench_read

    return bench_read.rows(seconds=3.0 if quick else 6.0)


def _fusion(quick: bool) -> list[Row]:
    from benchmarks import bench_fusion

    return bench_fusion.rows(queries_n=100 if quick else 300)


def _session(quick: bool) -> list[Row]:
    from benchmarks import bench_session

    return bench_session.rows(100, ("lz4",)) if quick else bench_session.rows(300)


def _batch(quick: bool) -> list[Row]:
    from benchmarks import bench_batch

    return bench_batch.rows(2, 2.0) if quick else bench_batch.rows(4, 4.0)


def _coding(quick: bool) -> list[Row]:
    from benchmarks import bench_coding

    return bench_coding.rows(presses=10, hour_frames=9_000) if quick else bench_coding.rows(20, 36_000)


def _agreement(quick: bool) -> list[Row]:
    from benchmarks import bench_agreement

    return bench_agreement.rows(20 if quick else 100, 10_000, 3, 3)


def _console(quick: bool) -> list[Row]:
    from benchmarks import bench_console

    return bench_console.rows(stride=8)


def _sim(quick: bool) -> list[Row]:
    from benchmarks import bench_sim

    return bench_sim.rows(seconds=1.5 if quick else 3.0)


def _sensor(quick: bool) -> list[Row]:
    from benchmarks import sensor_model

    return sensor_model.rows((1.0, 3.0) if quick else (1.0, 2.0, 3.0, 4.0))


BENCHMARKS: dict[str, Bench] = {
    "read": _read,
    "fusion": _fusion,
    "session": _session,
    "batch": _batch,
    "coding": _coding,
    "agreement": _agreement,
    "console": _console,
    "sim": _sim,
    "sensor": _sensor,
}
NOT_QUICK = ("console",)
HEAD = ("benchmark", "measure", "value", "side by side, same run", "ratio", "note")


def _cells(r: Row) -> tuple[str, ...]:
    return (r.bench, r.measure, r.value_text, r.versus, r.ratio_text, r.note)


def markdown(rows: list[Row], info: dict[str, str], seconds: float, argv: str) -> str:
    out = ["| machine | |", "|---|---|", *(f"| {k} | {v} |" for k, v in info.items()), ""]
    out += ["| " + " | ".join(HEAD) + " |", "|---|---|--:|---|--:|---|"]
    out += ["| " + " | ".join(c.replace("|", "\\|") for c in _cells(r)) + " |" for r in rows]
    out += ["", f"`{argv}` took {seconds / 60:.1f} min."]
    return "\n".join(out)


def text(rows: list[Row], info: dict[str, str], seconds: float, argv: str) -> str:
    out = [f"{k}: {v}" for k, v in info.items()] + [""]
    cells = [HEAD, *(_cells(r) for r in rows)]
    widths = [max(len(c[i]) for c in cells) for i in range(len(HEAD))]
    widths[-1] = 0
    right = (False, False, True, False, True, False)
    for i, c in enumerate(cells):
        line = "  ".join(x.rjust(w) if r else x.ljust(w) for x, w, r in zip(c, widths, right, strict=True))
        out.append(line.rstrip())
        if i == 0:
            out.append("  ".join("-" * max(w, 4) for w in widths))
    out += ["", f"{argv} took {seconds / 60:.1f} min."]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="smaller sizes, no console (about 2 minutes)")
    ap.add_argument("--markdown", action="store_true", help="print markdown tables (for docs/benchmarks.md)")
    ap.add_argument("--only", nargs="+", choices=tuple(BENCHMARKS), default=None, help="run only these")
    ap.add_argument("--skip", nargs="+", choices=tuple(BENCHMARKS), default=[], help="leave these out")
    args = ap.parse_args(argv)
    names = [
        n
        for n in (args.only or BENCHMARKS)
        if n not in args.skip and not (args.quick and args.only is None and n in NOT_QUICK)
    ]
    info = machine()
    rows: list[Row] = []
    failed = 0
    t0 = time.perf_counter()
    for name in names:
        print(f"running {name} ...", file=sys.stderr, flush=True)
        t = time.perf_counter()
        try:
            got = BENCHMARKS[name](args.quick)
        except Exception as e:  # one benchmark's failure is a row, and the others still run
            traceback.print_exc(file=sys.stderr)
            got = [Row(name, "FAILED", float("nan"), "", note=f"{type(e).__name__}: {e}".splitlines()[0])]
            failed += 1
        print(f"  {name}: {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
        rows += got
    seconds = time.perf_counter() - t0
    cmd = "python -m benchmarks" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:]))
    print((markdown if args.markdown else text)(rows, info, seconds, cmd))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
