"""Data-summary figures of trials: marker trajectories, gap maps, force-plate signals and COP paths.

Figures are functions of a :class:`~mobilebody.trial.Trial` and its computed summary; positions are shown in
metres and forces in newtons (SI), time in seconds from the start of the capture.
"""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure

from ..trial import Trial

__all__ = ["marker_figure", "force_plate_figure", "title_figure", "table_figure"]

_PREFERRED = ["LASI", "RASI", "LKNE", "RKNE", "LANK", "RANK", "LHEE", "RHEE", "LTOE", "RTOE"]
_A4 = (8.27, 11.69)
_TITLE_COLUMNS = 80


def _pick_markers(trial: Trial, n: int = 6) -> list[str]:
    labels = trial.measured_labels
    presence = dict(zip(trial.labels, trial.presence()))
    chosen = [name for name in _PREFERRED if name in labels and presence[name] > 0][:n]
    for name in labels:
        if len(chosen) >= n:
            break
        if name not in chosen and presence[name] > 0:
            chosen.append(name)
    return chosen


def _event_lines(ax, trial: Trial) -> None:
    colours = {"Left": "tab:red", "Right": "tab:green"}
    for event in trial.events:
        style = "-" if "Strike" in event.label else "--"
        ax.axvline(event.time, color=colours.get(event.context, "0.5"), ls=style, lw=0.6, alpha=0.7)


def marker_figure(trial: Trial, title: str) -> Figure:
    """Trajectories (x, y, z against time) of up to six markers and the gap map of all markers."""
    fig = Figure(figsize=_A4)
    grid = fig.add_gridspec(4, 1, height_ratios=[1, 1, 1, 1.6], hspace=0.35)
    t = trial.time
    names = _pick_markers(trial)
    for axis in range(3):
        ax = fig.add_subplot(grid[axis])
        for name in names:
            ax.plot(t, trial.marker(name)[:, axis], lw=0.9, label=name)
        _event_lines(ax, trial)
        ax.set_ylabel(f"{'xyz'[axis]} (m)")
        if axis == 0:
            ax.set_title(f"{title}: marker trajectories (lab frame; lines = events)", fontsize=10)
            if names:
                ax.legend(fontsize=7, ncol=6, loc="upper center", bbox_to_anchor=(0.5, 1.0), frameon=False)
        if axis == 2:
            ax.set_xlabel("time (s)")
    ax = fig.add_subplot(grid[3])
    labels = trial.measured_labels
    if labels:
        idx = [trial.labels.index(name) for name in labels]
        missing = ~np.isfinite(trial.markers[:, idx]).all(axis=2)
        ax.imshow(missing.T, aspect="auto", interpolation="nearest", cmap="Greys", vmin=0, vmax=1,
                  extent=(t[0], t[-1] + 1 / trial.rate, len(labels) - 0.5, -0.5))
        step = max(1, len(labels) // 40)
        ax.set_yticks(range(0, len(labels), step))
        ticks = [f"{labels[i]} ({100 * missing[:, i].mean():.0f}%)" for i in range(0, len(labels), step)]
        ax.set_yticklabels(ticks, fontsize=5)
        # room for the longest label (about 0.62 em a character at 5 pt, plus the ticks) inside the page
        fig.subplots_adjust(left=max(0.125, (0.62 * 5 * max(map(len, ticks)) + 12) / (72 * _A4[0]) + 0.01))
    ax.set_xlabel("time (s)")
    ax.set_title(f"gaps: black = missing sample ({len(labels)} markers, % missing in brackets)", fontsize=9)
    return fig


def force_plate_figure(trial: Trial, title: str) -> Figure:
    """Ground reaction force components of every plate against time, and the COP paths on the plate outlines."""
    plates = trial.force_plates
    fig = Figure(figsize=_A4)
    grid = fig.add_gridspec(4, 1, height_ratios=[1, 1, 1, 1.8], hspace=0.35)
    t = np.arange(plates.n_samples) / plates.rate + (trial.first_frame - 1) / trial.rate
    for axis in range(3):
        ax = fig.add_subplot(grid[axis])
        for p in range(plates.n_plates):
            ax.plot(t, plates.force[:, p, axis], lw=0.8, label=f"plate {p + 1} (TYPE {plates.types[p]})")
        _event_lines(ax, trial)
        ax.set_ylabel(f"F{'xyz'[axis]} (N)")
        if axis == 0:
            ax.set_title(f"{title}: ground reaction force on the subject, lab frame", fontsize=10)
            ax.legend(fontsize=7, ncol=4, frameon=False)
        if axis == 2:
            ax.set_xlabel("time (s)")
    ax = fig.add_subplot(grid[3])
    for p in range(plates.n_plates):
        outline = np.vstack([plates.corners[p], plates.corners[p][:1]])
        ax.plot(outline[:, 0], outline[:, 1], color="0.4", lw=0.8)
        ax.text(*plates.centre[p, :2], str(p + 1), ha="center", va="center", color="0.6", fontsize=14)
        ax.plot(plates.cop[:, p, 0], plates.cop[:, p, 1], ".", ms=1.0)
    presence = dict(zip(trial.labels, trial.presence()))
    for name in ("LHEE", "RHEE", "LTOE", "RTOE"):
        if presence.get(name, 0) > 0:
            xy = trial.marker(name)
            ax.plot(xy[:, 0], xy[:, 1], lw=0.5, color="tab:red" if name[0] == "L" else "tab:green", alpha=0.5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"centre of pressure (Fz > {plates.threshold:g} N) on the plates; heel/toe paths (L red, R green)",
                 fontsize=9)
    return fig


def table_figure(title: str, header: list[str], rows: list[list[str]], notes: list[str] = (),
                 widths: list[float] | None = None) -> Figure:
    """A page with a title, a table (column ``widths`` as fractions of the page) and notes."""
    fig = Figure(figsize=_A4)
    # a title longer than the page is wide (about 65 bold characters at 14 pt) gets a smaller font
    fig.text(0.5, 0.96, title, ha="center", va="top", fontsize=min(14.0, 14.0 * 65 / max(len(title), 1)),
             weight="bold")
    ax = fig.add_axes((0.03, 0.15, 0.94, 0.77))
    ax.axis("off")
    if rows:
        table = ax.table(cellText=rows, colLabels=header, loc="upper center", cellLoc="left",
                         colWidths=widths)
        table.auto_set_font_size(False)
        table.set_fontsize(6.5)
        table.scale(1.0, 1.25)
    # notes wrap to the page width (about 150 characters at 7 pt), each note a paragraph
    lines = [line for note in notes for line in textwrap.wrap(note, 140)]
    for i, line in enumerate(lines):
        fig.text(0.04, 0.125 - 0.015 * i, line, fontsize=7, va="top")
    return fig


def title_figure(title: str, lines: list[str]) -> Figure:
    """Title page: the report name and its headline metrics."""
    fig = Figure(figsize=_A4)
    fig.text(0.5, 0.85, title, ha="center", fontsize=20, weight="bold")
    # 10 pt monospace between the 0.1 margins of A4 holds 80 characters: longer lines wrap, indented
    wrapped = [part for line in lines
               for part in (textwrap.wrap(line, _TITLE_COLUMNS, subsequent_indent="    ", break_on_hyphens=False)
                            or [""])]
    # and they step down the page by 0.028 of its height; more than fit above the bottom margin step closer
    step = min(0.028, 0.72 / max(len(wrapped), 1))
    for i, line in enumerate(wrapped):
        fig.text(0.1, 0.75 - step * i, line, fontsize=10 * step / 0.028, family="monospace")
    return fig
