"""Figures as PNG (off-screen): the thesis' figures of ``gazewoz analyze`` (matplotlib) and the head-yaw
error heatmaps of ``hye evaluate``."""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.analysis.report_html import FigureEntry

FIGURES = {
    "fig5_5_looking.png": "Fig. 5.5: Looking (white), Not Looking (black) per participant; grey: not interacting",
    "fig5_6_looking_over_time.png": "Fig. 5.6: participants Looking at the robot and still interacting over time",
    "fig4_measures.png": "Figs. 4.8-4.10: time at OB, JA / !JA and CH / !CH per stage (mean over participants)",
    "fig6_4_influence.png": "Fig. 6.4: normalised Positive and Reverse influence per group",
    "fig7_4_displacement.png": "Fig. 7.4: lateral displacement at Entry, Pass and Final per condition",
}


def analysis_figures(out: Path, res: Any, rates: Sequence[Any]) -> list[FigureEntry]:
    """The thesis' figures for the results ``res`` as PNG files in ``out``, in the order of the report.

    Every figure of ``FIGURES`` has an entry: drawn where the study has its kind of data (a figure or
    panel with nothing to show says why in the figure itself, centred, and in the entry's ``note``), not
    drawn (``name`` empty, ``note`` why) where the study has none of it (no choices, no passers-by)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipelines.session.atomic import atomic_write

    coded = _coded_units(res)
    stage_rows = [r for r in res.measures if r.stage not in ("pre", "cue-issuing", "post")]
    plan: dict[str, tuple[str, Callable[[], tuple[Any, str]] | None]] = {
        "fig5_5_looking.png": ("no participant", (lambda: _looking_raster(plt, coded)) if res.units else None),
        "fig5_6_looking_over_time.png": (
            "no participant",
            (lambda: _looking_over_time(plt, coded)) if res.units else None,
        ),
        "fig4_measures.png": ("no participant", (lambda: _stage_measures(plt, stage_rows)) if res.units else None),
        "fig6_4_influence.png": (
            "no participant has a choice pair (choice1 and choice2 events)",
            (lambda: _influence(plt, rates)) if rates else None,
        ),
        "fig7_4_displacement.png": (
            "no passer-by with Entry, Pass and Final notes",
            (lambda: _displacement(plt, res.displacement)) if res.displacement else None,
        ),
    }
    entries = []
    for name, (why_not, draw) in plan.items():
        if draw is None:
            entries.append(FigureEntry("", FIGURES[name], why_not))
            continue
        fig, note = draw()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        data = buf.getvalue()
        atomic_write(out / name, lambda f, data=data: f.write(data))
        entries.append(FigureEntry(name, FIGURES[name], note))
    return entries


def say(ax: Any, text: str) -> None:
    """An axes with nothing to show: the reason, centred, instead of an empty box with a made-up scale."""
    ax.tick_params(left=False, labelleft=False, bottom=False, labelbottom=False)  # not set_yticks: sharey
    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(text, 40)), ha="center", va="center", transform=ax.transAxes, color="0.3")


def _coded_units(res: Any) -> list[tuple[Any, np.ndarray]]:
    """Each participant with a coded frame, and which of their frames are coded."""
    units = [u for u in res.units if len(u.t_ns)]
    coded = [(u, np.array([c is not None for c in u.code], bool)) for u in units]
    return [(u, m) for u, m in coded if m.any()]


NO_GAZE = "no participant has a frame with gaze (none coded, or not in view)"


def _looking_raster(plt: Any, coded: Sequence[tuple[Any, np.ndarray]]) -> tuple[Any, str]:
    """Fig. 5.5: one row per participant, white while Looking, black while not, grey once they left."""
    if not coded:
        fig, ax = plt.subplots(figsize=(8, 2), layout="constrained")
        say(ax, NO_GAZE)
        return fig, NO_GAZE
    step = 0.1
    end = max(float(u.t_s[m][-1] - u.t_s[m][0]) for u, m in coded)
    grid = np.arange(0.0, end + step, step)
    img = np.full((len(coded), len(grid)), 0.6)  # grey: no longer (or not yet) in the interaction
    for i, (u, m) in enumerate(coded):
        rel = u.t_s[m] - u.t_s[m][0]
        codes = u.code[m]
        idx = np.clip(np.searchsorted(rel, grid, side="right") - 1, 0, len(rel) - 1)
        inside = grid <= rel[-1] + 1e-9
        img[i, inside] = np.array([1.0 if codes[j] == "robot" else 0.0 for j in idx[inside]])
    fig, ax = plt.subplots(figsize=(8, 0.3 * len(coded) + 1.2), layout="constrained")
    extent = (0, max(end, step), len(coded), 0)
    ax.imshow(img, aspect="auto", cmap="gray", vmin=0, vmax=1, interpolation="nearest", extent=extent)
    ax.set_yticks(np.arange(len(coded)) + 0.5, [u.participant for u, _ in coded], fontsize=7)
    ax.set_xlabel("time since the start of the interaction (s)")
    return fig, ""


def _looking_over_time(plt: Any, coded: Sequence[tuple[Any, np.ndarray]]) -> tuple[Any, str]:
    """Fig. 5.6: how many participants are Looking, and how many still interacting, over time."""
    from pipelines.analysis.measures import looking_over_time

    fig, ax = plt.subplots(figsize=(8, 3), layout="constrained")
    if not coded:
        say(ax, NO_GAZE)
        return fig, NO_GAZE
    g, n_look, n_in = looking_over_time([(u.t_s, u.code) for u, _ in coded], step_s=0.5)
    ax.step(g, n_in, where="post", color="0.5", label="still interacting")
    ax.step(g, n_look, where="post", color="k", label="Looking at the robot")
    ax.set_xlabel("time since the start of the interaction (s)")
    ax.set_ylabel("participants")
    ax.set_ylim(0, max(int(n_in.max(initial=0)), 1) + 0.5)
    ax.legend()
    return fig, ""


STAGE_PANELS = (
    (("%t(OBvs!OB)",), "time at either object", "no participant has a measured stage (no frame with gaze)"),
    (("%t(JAvsTotal)", "%t(!JAvsTotal)"), "JA / !JA object", "no JA cue in these sessions (JA measures need one)"),
    (("%t(CHvsTotal)", "%t(!CHvsTotal)"), "chosen / not chosen object", "no choice in these sessions (CH needs one)"),
)


def _stage_measures(plt: Any, stage_rows: Sequence[Any]) -> tuple[Any, str]:
    """Figs. 4.8-4.10: the §4.2 measures per stage and condition, mean over participants; a panel
    with no measure says why. Stage names are turned so that they never overlap."""
    stages = list(dict.fromkeys(r.stage for r in stage_rows))
    conditions = sorted({r.condition for r in stage_rows})
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2), sharey=True, layout="constrained")
    notes = []
    for ax, (names, title, why_not) in zip(axes, STAGE_PANELS, strict=True):
        ax.set_title(title, fontsize=10)
        drawn = False
        for cond in conditions:
            for name in names:
                y = [
                    _mean([r.value for r in stage_rows if (r.stage, r.measure, r.condition) == (s, name, cond)])
                    for s in stages
                ]
                if np.isfinite(y).any():
                    ax.plot(range(len(stages)), y, marker="o", label=f"{name} {cond}")
                    drawn = True
        if not drawn:
            say(ax, why_not)
            notes.append(f"{title}: {why_not}")
            continue
        ax.set_xticks(range(len(stages)), stages, rotation=90, fontsize=8)
        ax.set_ylim(0, 100)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.32), ncol=2, frameon=False)
    axes[0].set_ylabel("% of time")
    axes[0].tick_params(labelleft=True)
    return fig, "; ".join(notes)


def _mean(x: Sequence[float]) -> float:
    return float(np.mean(x)) if len(x) else math.nan


def _influence(plt: Any, rates: Sequence[Any]) -> tuple[Any, str]:
    """Fig. 6.4: normalised Positive and Reverse influence per group, each bar labelled with its count
    (k / of); a rate nobody could have is no bar, and says so."""
    shown = [r for r in rates if r.group != "JA" and r.n]
    fig, ax = plt.subplots(figsize=(6.5, 3.6), layout="constrained")
    x = np.arange(len(shown))
    gaps = []
    for dx, kind, of, color in ((-0.2, "Positive", "!JA", "0.3"), (0.2, "Reverse", "JA", "0.7")):
        pct = np.array([getattr(r, f"{kind.lower()}_pct") for r in shown], float)
        ax.bar(x + dx, np.nan_to_num(pct), 0.4, label=f"{kind} (of Choice 1 = {of})", color=color)
        for xi, r, v in zip(x, shown, pct, strict=True):
            n_of = r.n_first_not_ja if kind == "Positive" else r.n_first_ja
            text = f"{r.counts[kind]}/{n_of}" if np.isfinite(v) else f"none with\nChoice 1 = {of}"
            ax.text(xi + dx, (v if np.isfinite(v) else 0) + 2, text, ha="center", va="bottom", fontsize=7)
            if not np.isfinite(v):
                gaps.append(f"{r.group} has no participant with Choice 1 = {of} ({kind} % undefined)")
    ax.set_xticks(x, [f"{r.group}\n(n={r.n})" for r in shown])
    ax.set_ylim(0, 115)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel("% of participants")
    ax.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)
    if not shown:
        say(ax, "no group has a participant who could move either way (needs Choice 1 = JA or !JA)")
    return fig, "; ".join(gaps)


def _displacement(plt: Any, displacement: Sequence[Any]) -> tuple[Any, str]:
    """Fig. 7.4: lateral displacement at Entry, Pass and Final per condition (mean ± sd)."""
    from pipelines.analysis.measures import POINTS

    fig, ax = plt.subplots(figsize=(6, 3.4), layout="constrained")
    single = []
    for cond in sorted({d.condition for d in displacement}):
        v = np.array([d.values for d in displacement if d.condition == cond])
        if len(v) < 2:
            single.append(cond)
        ax.errorbar(
            POINTS,
            v.mean(axis=0),
            yerr=v.std(axis=0, ddof=1) if len(v) > 1 else None,
            marker="o",
            capsize=3,
            label=f"{cond} (n={len(v)})",
        )
    ax.set_ylabel("lateral displacement (m)")
    ax.legend()
    note = f"one passer-by in {', '.join(single)}: no sd to draw (needs ≥ 2)" if single else ""
    return fig, note


def yaw_error_heatmap_png(grid: Any, beta_edges: Any, x_edges: Any, title: str, path: Path, vmax: float = 30.0) -> None:
    """A Fig. 5.16-style heatmap (``hye evaluate``): β across, x_person down, colour = MAE (0 to vmax °),
    each cell's MAE written in it, grey = no estimate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipelines.errors import UserError

    h, w = grid.shape
    fig, ax = plt.subplots(figsize=(1.6 + 0.5 * w, 1.4 + 0.4 * h))
    cmap = plt.get_cmap("turbo").with_extremes(bad=(0.78, 0.78, 0.78))
    im = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0, vmax=vmax, aspect="auto")
    for i, j in zip(*np.nonzero(np.isfinite(grid)), strict=True):
        r, g, b, _ = cmap(min(grid[i, j] / vmax, 1.0))
        dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5
        ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=8, color="white" if dark else "black")
    ax.set_xticks(np.arange(w), [f"{b:+.0f}" for b in beta_edges[:w]])
    ax.set_yticks(np.arange(h), [f"{(x_edges[i] + x_edges[i + 1]) / 2:.2f}" for i in range(h)])
    ax.set_xlabel("β (°), lower edge of the bin")
    ax.set_ylabel("x_person (m)")
    ax.set_title(f"{title}: MAE (°), grey = no estimate", fontsize=10)
    fig.colorbar(im, ax=ax, label="MAE (°)")
    fig.tight_layout()
    try:
        fig.savefig(path, format="png", dpi=100)
    except OSError:
        raise UserError(f"{path}: cannot write") from None
    finally:
        plt.close(fig)


def roc_png(fpr: Any, tpr: Any, auc: float, best: tuple[float, float, float], path: Path) -> None:
    """The ROC of P(Looking) against the coders (``hye evaluate --codes``), with the threshold that
    agrees best with them marked: ``best`` is (its false-positive rate, its true-positive rate, it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipelines.session.atomic import atomic_write

    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    ax.plot([0, 1], [0, 1], color="0.7", lw=1, ls="--")
    ax.plot(fpr, tpr, color="k", lw=1.5, label=f"P(Looking), AUC {auc:.3f}")
    ax.plot([best[0]], [best[1]], "o", color="tab:red", label=f"best κ at P ≥ {best[2]:.2f}")
    ax.set_xlabel("Not Looking (coders) estimated Looking")
    ax.set_ylabel("Looking (coders) estimated Looking")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    data = buf.getvalue()
    atomic_write(path, lambda f: f.write(data))
