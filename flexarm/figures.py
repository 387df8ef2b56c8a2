"""Figures in the style of the note's Figs. 7-18: path, gains and torques of a run.

matplotlib is imported here only (with the non-interactive Agg backend), so the rest of
the library works without a display.
"""

from __future__ import annotations

from pathlib import Path

from flexarm.results import atomic_path
from flexarm.simulate import SimulationResult


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_tracking(result: SimulationResult, path: Path, title: str) -> None:
    """Path, gains and torques of a run side by side (the note's Figs. 7-15).

    The end-effector path against the desired path (Figs. 7, 10, 13), the gain history
    (Figs. 8, 11, 14) and the motor torques (Figs. 9, 12, 15).
    """
    plt = _pyplot()
    gains = [k for k in result.logs if k[:2] in ("Kp", "Kd") and k[2:].isdigit()]
    ncols = 3 if gains else 2
    fig, axes = plt.subplots(1, ncols, figsize=(5.2 * ncols, 4.8), constrained_layout=True)
    ax = axes[0]
    ax.plot(result.p_d[:, 0], result.p_d[:, 1], "k--", lw=1.0, label="desired")
    ax.plot(result.position[:, 0], result.position[:, 1], "C0", lw=1.2, label="end effector")
    ax.plot(*result.position[0, :2], "o", color="C1", label="start")
    ax.set_xlabel(f"{result.task_names[0]} [m]")
    ax.set_ylabel(f"{result.task_names[1]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="center")
    ax.set_title("trajectory")
    if gains:
        ax = axes[1]
        for k in gains:
            ax.plot(result.t, result.logs[k], lw=1.0, label=_gain_label(k))
        ax.set_xlabel("time [s]")
        ax.set_ylabel("gain [N/m, N·s/m]")
        ax.legend()
        ax.set_title("control gains")
    ax = axes[-1]
    for j in range(result.tau.shape[1]):
        ax.plot(result.t, result.tau[:, j], lw=1.0, label=f"$\\tau_{j + 1}$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("torque [N·m]")
    ax.legend()
    ax.set_title("control input torque")
    fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _gain_label(name: str) -> str:
    """``Kp1`` -> ``$K_{p,1}$``."""
    return f"$K_{{{name[1]},{name[2:]}}}$"

