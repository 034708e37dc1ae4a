"""PNG figures of closed-loop runs, laid out like the paper's Figs. 2–8 (Section IV).

Every function takes `RunRecord`s, so `auv paper` (runs made in-process) and a log reader
(`auv plot`) draw the same figures. Each run gets the five plots of the paper's proposed-
controller set (trajectory, position, error, Euler angles, inputs); a run of a controller the
paper shows carries the paper's figure number in its file name and title, any other run an
unnumbered name. With two runs or more, a first-10-s attitude comparison is added (Figs. 5
vs 8).

Figures are built on `matplotlib.figure.Figure` (Agg canvas): no pyplot state, no display.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.figure import Figure

from auv_tools.offline.closed_loop import RunRecord

DPI = 110
AXES = ("x", "y", "z")
EULER_NAMES = (r"roll $\phi$", r"pitch $\theta$", r"yaw $\psi$")
NORM = r"$|\tilde{\xi}|$"
CONTROLLER_LABELS = {"proposed": "proposed controller", "simple": "simple controller",
                     "paper": "proposed controller, paper profile", "tuned": "tuned profile",
                     "baseline": "baseline (constant bearing + PID)"}

# The paper's figure number for (controller, plot kind); kinds not listed are unnumbered.
PAPER_FIGURES = {
    ("proposed", "trajectory"): 2,
    ("proposed", "position"): 3,
    ("proposed", "error"): 4,
    ("proposed", "euler"): 5,
    ("proposed", "inputs"): 6,
    ("simple", "error"): 7,
    ("simple", "euler"): 8,
}
PAPER_FIGURES.update({("paper", kind): n for (law, kind), n in list(PAPER_FIGURES.items()) if law == "proposed"})
"""`auv paper` names its runs by profile: the paper profile is the paper's proposed controller."""

PLOT_TITLES = {
    "trajectory": "Actual and reference trajectories",
    "position": "Position and reference position components vs time",
    "error": "Position tracking error vs time",
    "euler": "Orientation (Euler roll, pitch, yaw) vs time",
    "inputs": "Control force and torque inputs vs time",
}


def run_label(run: RunRecord) -> str:
    """Human name of the run's controller, as the paper's captions say it."""
    return CONTROLLER_LABELS.get(run.name, run.name)


def _slug(name: str) -> str:
    """A file-name-safe form of a run name (log files may carry any text)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-") or "run"


def _title(run: RunRecord, kind: str) -> str:
    number = PAPER_FIGURES.get((run.name, kind))
    prefix = f"Fig. {number} " if number else ""
    note = f" — diverged at t = {run.t[-1]:.2f} s" if run.diverged and len(run.t) else ""
    return f"{prefix}({run_label(run)}) {PLOT_TITLES[kind]}{note}"


def _file_name(run: RunRecord, kind: str) -> str:
    number = PAPER_FIGURES.get((run.name, kind))
    prefix = f"fig{number}_" if number else ""
    return f"{prefix}{kind}_{_slug(run.name)}.png"


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def trajectory_figure(run: RunRecord) -> Figure:
    """Fig. 2: 3-D path of B against ξ_r, NED with the z axis drawn downwards (depth)."""
    fig = Figure(figsize=(7.0, 6.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.plot(*run.xi.T, color="tab:blue", lw=1.4, label=r"vehicle $\xi$")
    ax.plot(*run.xi_r.T, "--", color="tab:red", lw=1.2, label=r"reference $\xi_r$")
    ax.scatter(*run.xi[0], color="tab:blue", marker="o", s=25, label=r"$\xi(0)$")
    ax.scatter(*run.xi_r[0], color="tab:red", marker="o", s=25, label=r"$\xi_r(0)$")
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("z depth [m]")
    ax.invert_zaxis()
    ax.view_init(elev=25, azim=-120)
    ax.legend(loc="upper left")
    ax.set_title(_title(run, "trajectory"), fontsize=10)
    return fig


def position_figure(run: RunRecord) -> Figure:
    """Fig. 3: each component of ξ against ξ_r."""
    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(run.t, run.xi[:, i], color="tab:blue", lw=1.2, label=r"vehicle $\xi$")
        ax.plot(run.t, run.xi_r[:, i], "--", color="tab:red", lw=1.2, label=r"reference $\xi_r$")
        ax.set_ylabel(f"{AXES[i]} [m]")
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=8)
    axes[2].invert_yaxis()
    axes[2].set_ylabel("z depth [m]")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(run, "position"), fontsize=10)
    return fig


def error_figure(run: RunRecord) -> Figure:
    """Figs. 4/7: components of ξ̃ = ξ − ξ_r and |ξ̃|; a log panel shows the steady residual."""
    err = run.xi - run.xi_r
    norm = run.err
    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    lin, log = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    for i in range(3):
        lin.plot(run.t, err[:, i], lw=1.2, label=rf"$\tilde{{\xi}}_{AXES[i]}$")
    lin.plot(run.t, norm, color="black", lw=1.0, label=NORM)
    lin.axhline(0.0, color="grey", lw=0.6)
    lin.set_ylabel("position error [m]")
    lin.grid(alpha=0.3)
    lin.legend(loc="upper right", fontsize=8)
    log.semilogy(run.t, np.maximum(norm, 1e-6), color="black", lw=1.0)
    for level in (0.5, 0.1):
        log.axhline(level, ls=":", color="grey", lw=0.8)
    log.text(0.995, 0.97, "dotted: 0.5 m and 0.1 m (settling thresholds)", transform=log.transAxes,
             ha="right", va="top", fontsize=8, color="grey")
    log.set_ylabel(NORM + " [m], log scale")
    log.set_xlabel("t [s]")
    log.grid(alpha=0.3, which="both")
    fig.suptitle(_title(run, "error"), fontsize=10)
    return fig


def euler_figure(run: RunRecord) -> Figure:
    """Figs. 5/8: roll, pitch and yaw (unwrapped) in degrees."""
    euler = np.degrees(run.euler)
    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for ax, values, name in zip(axes, euler.T, EULER_NAMES):
        ax.plot(run.t, values, color="tab:blue", lw=1.2)
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(run, "euler"), fontsize=10)
    return fig


def inputs_figure(run: RunRecord) -> Figure:
    """Fig. 6: applied thrust T and torques Γ, with the actuator limits as dashed lines."""
    fig = Figure(figsize=(8.0, 7.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    signals = [(run.thrust, run.thrust_max, "$T$ [N]")]
    signals += [(run.torque[:, i], float(run.torque_max[i]), rf"$\Gamma_{AXES[i]}$ [N·m]") for i in range(3)]
    for ax, (values, limit, label) in zip(axes, signals):
        ax.plot(run.t, values, color="tab:blue", lw=1.0, label="applied")
        ax.axhline(limit, ls="--", color="tab:red", lw=1.0, label="actuator limit")
        ax.axhline(-limit, ls="--", color="tab:red", lw=1.0)
        ax.set_ylim(-1.2 * limit, 1.2 * limit)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    torque_limits = sorted({float(v) for v in run.torque_max})
    limits = f"±{run.thrust_max:g} N, ±" + "/".join(f"{v:g}" for v in torque_limits) + " N·m"
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, [labels[0], f"{labels[1]} ({limits})"], loc="outside lower center", ncols=2,
               fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(run, "inputs"), fontsize=10)
    return fig


def attitude_comparison_figure(runs: list[RunRecord], window: float = 10.0) -> Figure:
    """Figs. 5 vs 8: the controllers' Euler angles over the first `window` seconds, overlaid."""
    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for run in runs:
        keep = run.t <= window
        euler = np.degrees(run.euler[keep])
        for ax, values in zip(axes, euler.T):
            ax.plot(run.t[keep], values, lw=1.3, label=run_label(run))
    for ax, name in zip(axes, EULER_NAMES):
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(0.0, window)
    names = " vs ".join(run_label(r) for r in runs)
    fig.suptitle(f"Attitude in the first {window:g} s: {names}", fontsize=10)
    return fig


FIGURES: dict[str, Callable[[RunRecord], Figure]] = {
    "trajectory": trajectory_figure,
    "position": position_figure,
    "error": error_figure,
    "euler": euler_figure,
    "inputs": inputs_figure,
}
"""Plot kind → the function that draws it (a Figure whose lines hold the run's series)."""


def run_figures(run: RunRecord) -> dict[str, Figure]:
    """The five figures of one run, by file name; none for a run without samples."""
    if len(run.t) == 0:
        return {}
    return {_file_name(run, kind): draw(run) for kind, draw in FIGURES.items()}


def paper_figures(runs: dict[str, RunRecord]) -> dict[str, Figure]:
    """Every figure the given runs allow, by file name (what `write_paper_figures` saves).

    The keys name the runs (a key overrides the record's own name). The proposed run gives Figs.
    2–6, the simple run Figs. 7–8 (plus its unnumbered trajectory, position and inputs), and
    two runs or more the first-10-s attitude comparison."""
    named = [run if run.name == name else replace(run, name=name) for name, run in runs.items()]
    figures: dict[str, Figure] = {}
    for run in named:
        figures.update(run_figures(run))
    drawn = [run for run in named if len(run.t)]
    if len(drawn) >= 2:
        figures["attitude_first10s_comparison.png"] = attitude_comparison_figure(drawn)
    return figures


def write_paper_figures(runs: dict[str, RunRecord], out_dir: str | Path) -> list[Path]:
    """`paper_figures(runs)` saved into `out_dir` (created) as PNG; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [_save(fig, out / name) for name, fig in paper_figures(runs).items()]
