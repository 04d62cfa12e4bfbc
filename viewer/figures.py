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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipelines.analysis.measures import POINTS, looking_over_time

    made = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        data = buf.getvalue()
        from pipelines.session.atomic import atomic_write

        atomic_write(out / name, lambda f: f.write(data))
        made.append(name)

    units = [u for u in res.units if len(u.t_ns)]
    if units:
        step = 0.1
        coded = [(u, np.array([c is not None for c in u.code], bool)) for u in units]
        coded = [(u, m) for u, m in coded if m.any()]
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
        ax.imshow(
            img, aspect="auto", cmap="gray", vmin=0, vmax=1, interpolation="nearest", extent=(0, end, len(coded), 0)
        )
        ax.set_yticks(np.arange(len(coded)) + 0.5, [u.participant for u, _ in coded], fontsize=7)
        ax.set_xlabel("time since the start of the interaction (s)")
        save(fig, "fig5_5_looking.png")
        g, n_look, n_in = looking_over_time([(u.t_s, u.code) for u, _ in coded], step_s=0.5)
        fig, ax = plt.subplots(figsize=(8, 3))
        ax.step(g, n_in, where="post", color="0.5", label="still interacting")
        ax.step(g, n_look, where="post", color="k", label="Looking at the robot")
        ax.set_xlabel("time since the start of the interaction (s)")
        ax.set_ylabel("participants")
        ax.legend()
        save(fig, "fig5_6_looking_over_time.png")
    stage_rows = [r for r in res.measures if r.stage not in ("pre", "cue-issuing", "post")]
    if stage_rows:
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
        save(fig, "fig4_measures.png")
    if rates:
        shown = [r for r in rates if r.group != "JA" and r.n]
        fig, ax = plt.subplots(figsize=(6, 3.4))
        x = np.arange(len(shown))
        ax.bar(x - 0.2, [r.positive_pct for r in shown], 0.4, label="Positive (of Choice 1 = !JA)", color="0.3")
        ax.bar(x + 0.2, [r.reverse_pct for r in shown], 0.4, label="Reverse (of Choice 1 = JA)", color="0.7")
        ax.set_xticks(x, [f"{r.group}\n(n={r.n})" for r in shown])
        ax.set_ylabel("% of participants")
        ax.legend(fontsize=8)
        save(fig, "fig6_4_influence.png")
    if res.displacement:
        fig, ax = plt.subplots(figsize=(6, 3.4))
        for cond in sorted({d.condition for d in res.displacement}):
            v = np.array([d.values for d in res.displacement if d.condition == cond])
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
        save(fig, "fig7_4_displacement.png")
    return made


def yaw_error_heatmap_png(grid: Any, beta_edges: Any, x_edges: Any, title: str, path: Path, vmax: float = 30.0) -> None:
    """A Fig. 5.16-style heatmap (``hye evaluate``): β across, x_person down, colour = MAE (0 to vmax °),
    grey = no estimate."""
    import cv2

    from pipelines.errors import UserError

    cw, ch, left, top = 48, 36, 70, 50
    h, w = grid.shape
    img = np.full((top + h * ch + 60, left + w * cw + 20, 3), 255, np.uint8)
    vals = np.clip(np.nan_to_num(grid, nan=0) / vmax * 255, 0, 255).astype(np.uint8)
    colours = cv2.applyColorMap(vals.reshape(-1, 1), cv2.COLORMAP_TURBO).reshape(h, w, 3)
    font, black = cv2.FONT_HERSHEY_SIMPLEX, (0, 0, 0)
    for i in range(h):
        for j in range(w):
            y0, x0 = top + i * ch, left + j * cw
            c = (200, 200, 200) if np.isnan(grid[i, j]) else tuple(int(v) for v in colours[i, j])
            cv2.rectangle(img, (x0, y0), (x0 + cw - 1, y0 + ch - 1), c, -1)
            if not np.isnan(grid[i, j]):
                cv2.putText(img, f"{grid[i, j]:.0f}", (x0 + 8, y0 + 24), font, 0.45, black, 1)
        x_mid = (x_edges[i] + x_edges[i + 1]) / 2
        cv2.putText(img, f"{x_mid:.2f}", (8, top + i * ch + 24), font, 0.4, black, 1)
    for j in range(w):
        cv2.putText(img, f"{beta_edges[j]:+.0f}", (left + j * cw + 4, top + h * ch + 18), font, 0.4, black, 1)
    cv2.putText(img, f"{title}: MAE deg (0-{vmax:.0f}), grey = no estimate", (8, 22), font, 0.5, black, 1)
    cv2.putText(img, "beta (deg) ->   rows: x_person (m)", (left, top + h * ch + 44), font, 0.45, black, 1)
    if not cv2.imwrite(str(path), img):
        raise UserError(f"{path}: cannot write")
