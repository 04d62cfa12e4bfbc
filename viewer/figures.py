"""Figures as PNG (off-screen): the thesis' figures of ``gazewoz analyze`` (matplotlib) and the head-yaw
error heatmaps of ``hye evaluate``."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

FIGURES = {
    "fig5_5_looking.png": "Fig. 5.5: Looking (white), Not Looking (black) per participant; grey: not interacting",
    "fig5_6_looking_over_time.png": "Fig. 5.6: participants Looking at the robot and still interacting over time",
    "fig4_measures.png": "Figs. 4.8-4.10: time at OB, JA / !JA and CH / !CH per stage (mean over participants)",
    "fig6_4_influence.png": "Fig. 6.4: normalised Positive and Reverse influence per group",
    "fig7_4_displacement.png": "Fig. 7.4: lateral displacement at Entry, Pass and Final per condition",
}


def analysis_figures(out: Path, res: Any, rates: Sequence[Any]) -> list[str]:
    """The thesis' figures that the results ``res`` have data for, as PNG files in ``out``;
    returns their names (keys of ``FIGURES``), in the order of the report."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipelines.session.atomic import atomic_write

    figures: dict[str, Any] = {}
    if any(len(u.t_ns) for u in res.units):
        coded = _coded_units(res)
        figures["fig5_5_looking.png"] = _looking_raster(plt, coded)
        figures["fig5_6_looking_over_time.png"] = _looking_over_time(plt, coded)
    stage_rows = [r for r in res.measures if r.stage not in ("pre", "cue-issuing", "post")]
    if stage_rows:
        figures["fig4_measures.png"] = _stage_measures(plt, stage_rows)
    if rates:
        figures["fig6_4_influence.png"] = _influence(plt, rates)
    if res.displacement:
        figures["fig7_4_displacement.png"] = _displacement(plt, res.displacement)
    for name, fig in figures.items():
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        data = buf.getvalue()
        atomic_write(out / name, lambda f, data=data: f.write(data))
    return list(figures)


def _coded_units(res: Any) -> list[tuple[Any, np.ndarray]]:
    """Each participant with a coded frame, and which of their frames are coded."""
    units = [u for u in res.units if len(u.t_ns)]
    coded = [(u, np.array([c is not None for c in u.code], bool)) for u in units]
    return [(u, m) for u, m in coded if m.any()]


def _looking_raster(plt: Any, coded: Sequence[tuple[Any, np.ndarray]]) -> Any:
    """Fig. 5.5: one row per participant, white while Looking, black while not, grey once they left."""
    step = 0.1
    end = max(float(u.t_s[m][-1] - u.t_s[m][0]) for u, m in coded) if coded else 0.0
    grid = np.arange(0.0, end + step, step)
    img = np.full((len(coded), len(grid)), 0.6)  # grey: no longer (or not yet) in the interaction
    for i, (u, m) in enumerate(coded):
        rel = u.t_s[m] - u.t_s[m][0]
        codes = u.code[m]
        idx = np.clip(np.searchsorted(rel, grid, side="right") - 1, 0, len(rel) - 1)
        inside = grid <= rel[-1] + 1e-9
        img[i, inside] = np.array([1.0 if codes[j] == "robot" else 0.0 for j in idx[inside]])
    fig, ax = plt.subplots(figsize=(8, 0.3 * len(coded) + 1.2))
    ax.imshow(img, aspect="auto", cmap="gray", vmin=0, vmax=1, interpolation="nearest", extent=(0, end, len(coded), 0))
    ax.set_yticks(np.arange(len(coded)) + 0.5, [u.participant for u, _ in coded], fontsize=7)
    ax.set_xlabel("time since the start of the interaction (s)")
    return fig


def _looking_over_time(plt: Any, coded: Sequence[tuple[Any, np.ndarray]]) -> Any:
    """Fig. 5.6: how many participants are Looking, and how many still interacting, over time."""
    from pipelines.analysis.measures import looking_over_time

    g, n_look, n_in = looking_over_time([(u.t_s, u.code) for u, _ in coded], step_s=0.5)
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.step(g, n_in, where="post", color="0.5", label="still interacting")
    ax.step(g, n_look, where="post", color="k", label="Looking at the robot")
    ax.set_xlabel("time since the start of the interaction (s)")
    ax.set_ylabel("participants")
    ax.legend()
    return fig


def _stage_measures(plt: Any, stage_rows: Sequence[Any]) -> Any:
    """Figs. 4.8-4.10: the §4.2 measures per stage and condition, mean over participants."""
    stages = list(dict.fromkeys(r.stage for r in stage_rows))
    panels = [("%t(OBvs!OB)",), ("%t(JAvsTotal)", "%t(!JAvsTotal)"), ("%t(CHvsTotal)", "%t(!CHvsTotal)")]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), sharey=True)
    for ax, names in zip(axes, panels, strict=True):
        for cond in sorted({r.condition for r in stage_rows}):
            for name in names:
                y = [
                    np.mean(
                        [r.value for r in stage_rows if r.stage == s and r.measure == name and r.condition == cond]
                        or [np.nan]
                    )
                    for s in stages
                ]
                ax.plot(stages, y, marker="o", label=f"{name} {cond}")
        ax.set_ylim(0, 100)
        ax.set_ylabel("% of time")
        ax.legend(fontsize=7)
    return fig


def _influence(plt: Any, rates: Sequence[Any]) -> Any:
    """Fig. 6.4: normalised Positive and Reverse influence per group."""
    shown = [r for r in rates if r.group != "JA" and r.n]
    fig, ax = plt.subplots(figsize=(6, 3.4))
    x = np.arange(len(shown))
    ax.bar(x - 0.2, [r.positive_pct for r in shown], 0.4, label="Positive (of Choice 1 = !JA)", color="0.3")
    ax.bar(x + 0.2, [r.reverse_pct for r in shown], 0.4, label="Reverse (of Choice 1 = JA)", color="0.7")
    ax.set_xticks(x, [f"{r.group}\n(n={r.n})" for r in shown])
    ax.set_ylabel("% of participants")
    ax.legend(fontsize=8)
    return fig


def _displacement(plt: Any, displacement: Sequence[Any]) -> Any:
    """Fig. 7.4: lateral displacement at Entry, Pass and Final per condition (mean ± sd)."""
    from pipelines.analysis.measures import POINTS

    fig, ax = plt.subplots(figsize=(6, 3.4))
    for cond in sorted({d.condition for d in displacement}):
        v = np.array([d.values for d in displacement if d.condition == cond])
        ax.errorbar(
            POINTS,
            v.mean(axis=0),
            yerr=v.std(axis=0, ddof=1) if len(v) > 1 else None,
            marker="o",
            capsize=3,
            label=cond,
        )
    ax.set_ylabel("lateral displacement (m)")
    ax.legend()
    return fig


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
