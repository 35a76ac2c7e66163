"""Contact sheet of dataset samples (``dcbf data show``): histories, labels and command arrows."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from teacher_drake.dataset.store import Dataset


def pick_rows(ds: Dataset, n: int, seed: int) -> np.ndarray:
    """``n`` transition rows, half of them (where there are any) steps the teacher intervened in, seeded."""
    if ds.n_transitions == 0:
        raise ValueError(f"{ds.folder} holds no transitions")
    rng = np.random.default_rng(seed)
    intervened = np.flatnonzero(ds.read("intervened", slice(None)) & ds.read("feasible", slice(None)))
    n = min(n, ds.n_transitions)
    take = rng.choice(intervened, min(n // 2, intervened.size), replace=False) if intervened.size else np.empty(0, np.int64)
    rest = np.setdiff1d(np.arange(ds.n_transitions), take)
    rows = np.concatenate([take, rng.choice(rest, n - take.size, replace=False)])
    return np.sort(rows)


def contact_sheet(ds: Dataset, out: str | Path, *, n: int = 12, seed: int = 0) -> Path:
    """Write a PNG: one row per sample, its three history frames (oldest first), then a panel with
    u_nom (grey arrow), the teacher's label u_safe (green; red cross where infeasible) and the
    augmented candidates of that state (dots, green where their label equals them, orange where moved)
    in the (omega, a) plane with the action box. Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = pick_rows(ds, n, seed)
    frames = ds.history_frames(rows)
    u_nom, u_safe = ds.read("u_nom", rows), ds.read("u_safe", rows)
    feasible, visible, speed = ds.read("feasible", rows), ds.read("visible", rows), ds.read("speed", rows)
    samples = ds.samples(rows)
    logged = int(np.count_nonzero(feasible))  # ``samples`` lists the logged commands first, then the augmented ones
    aug_state, aug_u, aug_moved = samples["state"][logged:], samples["u"][logged:], samples["intervened"][logged:]
    meta = ds.meta
    stride = ds.history_stride
    fig, axes = plt.subplots(len(rows), 4, figsize=(10, 1.7 * len(rows)), squeeze=False, gridspec_kw={"width_ratios": [2, 2, 2, 1.3]})
    for i, row in enumerate(rows):
        for j in range(3):
            ax = axes[i, j]
            ax.imshow(frames[i, j])
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(("t-2D", "t-D", "t")[j] + f" (D = {stride})", fontsize=8)
        axes[i, 0].set_ylabel(f"row {row}\nv {speed[i]:.2f} m/s\nc={'1' if visible[i] else '0'}", fontsize=7)
        ax = axes[i, 3]
        ax.add_patch(plt.Rectangle((-meta["omega_max"], meta["a_min"]), 2 * meta["omega_max"], meta["a_max"] - meta["a_min"], fill=False, lw=0.6))
        mine = aug_state == row
        ax.scatter(aug_u[mine][:, 1], aug_u[mine][:, 0], s=6, c=np.where(aug_moved[mine], "tab:orange", "tab:green"), zorder=2)
        ax.annotate("", xy=(u_nom[i, 1], u_nom[i, 0]), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "grey", "lw": 1.2})
        if feasible[i]:
            ax.annotate("", xy=(u_safe[i, 1], u_safe[i, 0]), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:green", "lw": 1.5})
            label = f"u_nom ({u_nom[i, 0]:+.2f}, {u_nom[i, 1]:+.2f})\nu_safe ({u_safe[i, 0]:+.2f}, {u_safe[i, 1]:+.2f})"
        else:
            ax.plot([u_nom[i, 1]], [u_nom[i, 0]], "x", color="tab:red")
            label = f"u_nom ({u_nom[i, 0]:+.2f}, {u_nom[i, 1]:+.2f})\ninfeasible"
        ax.set_xlim(-1.1 * meta["omega_max"], 1.1 * meta["omega_max"])
        ax.set_ylim(1.1 * meta["a_min"], 1.1 * meta["a_max"])
        ax.tick_params(labelsize=6)
        ax.set_title(label, fontsize=6)
        if i == len(rows) - 1:
            ax.set_xlabel("omega (rad/s)", fontsize=7)
            ax.set_ylabel("a (m/s^2)", fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
