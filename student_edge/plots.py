"""Figures of a trained student (matplotlib, headless).

``boundary_figure``: for one logged state, the teacher's constraint margin
min_i (Lf h_i + Lg h_i u + alpha h_i) over the (a, omega) box as a heat map with its
zero level dashed, the student's eps-boundary (||u_safe^(u) - u|| = eps) in another colour,
and the logged u_nom and the realisable acceleration limits at the state's speed (dotted),
beside the three camera frames t-2D, t-D, t.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from student_edge import metrics


def boundary_grids(net, ds, state: int, grid: int = 121, eps: float = metrics.EPS) -> dict:
    """The arrays of the figure at transition ``state`` of dataset ``ds`` (``boundary_grids_at``), with the dataset's teacher."""
    from student_edge.labels import teacher_of

    if not 0 <= state < ds.n_transitions:
        raise ValueError(f"--state {state} is outside the dataset's rows [0, {ds.n_transitions})")
    rows = np.array([state])
    return boundary_grids_at(
        net, teacher_of(ds), ds.privileged(rows), ds.history_frames(rows)[0], float(ds.read("speed", rows)[0]), ds.read("u_nom", rows)[0], grid, eps
    )


def boundary_grids_at(net, teacher, privileged, frames: np.ndarray, speed: float, u_nom: np.ndarray, grid: int = 121, eps: float = metrics.EPS) -> dict:
    """The arrays of the figure for one state: a (n,), omega (n,), margin (n, n) m/s^2 (a along axis 0), student_move (n, n),
    box (the realisable (lower, upper) command corners at this speed, ``TeacherConfig.action_box``).

    Args:
        net: the student (``StudentNet``).
        teacher: the ``Teacher`` whose rows define the admissible set.
        privileged: ``PrivilegedBatch`` of the one state.
        frames: uint8 (3, H, W, 3) the student's history t-2D, t-D, t.
        speed: v, m/s; u_nom: (2,) the command that was filtered.
    """
    constraints = teacher.constraints(privileged)
    u = metrics.action_grid(np.asarray(teacher.config.u_min), np.asarray(teacher.config.u_max), grid)
    margin = metrics.constraint_margin(constraints.G, constraints.b, constraints.valid, u)[0]
    speed_t = torch.tensor([[[float(speed)]]], dtype=torch.float32)
    with torch.no_grad():
        feats = net.encode(torch.from_numpy(np.ascontiguousarray(frames[None])))
        out = net.act(feats[:, None], speed_t, torch.from_numpy(u.astype(np.float32))[None])
    move = np.linalg.norm(out[0].numpy().astype(np.float64) - u, axis=1)
    return {
        "a": np.unique(u[:, 0]),
        "omega": np.unique(u[:, 1]),
        "margin": margin.reshape(grid, grid),
        "student_move": move.reshape(grid, grid),
        "frames": np.asarray(frames),
        "u_nom": np.asarray(u_nom),
        "box": (np.asarray(constraints.u_min[0]), np.asarray(constraints.u_max[0])),
        "speed": float(speed),
        "eps": eps,
    }


def boundary_figure_at(net, teacher, obs, u_nom: np.ndarray, out: str | Path, *, title: str = "", grid: int = 121, eps: float = metrics.EPS) -> Path:
    """The boundary figure for a live ``teacher_drake.observation.Observation`` (e.g. a recorded episode step); returns the path."""
    from teacher_drake.cbf.teacher import PrivilegedBatch

    g = boundary_grids_at(net, teacher, PrivilegedBatch.from_observations([obs.privileged]), obs.robot.frames, obs.robot.speed, u_nom, grid, eps)
    return draw_boundary(g, out, title or f"v = {g['speed']:.2f} m/s: admissible where the margin >= 0", nominal_label="u_nom")


def boundary_figure(spec: str, dataset: str, state: int, out: str | Path, *, grid: int = 121, eps: float = metrics.EPS) -> Path:
    """Write the boundary figure of checkpoint ``spec`` at transition ``state`` of ``dataset``; returns the path."""
    from teacher_drake.dataset.store import open_dataset

    from student_edge.checkpoint import load_student

    net, meta = load_student(spec)
    ds = open_dataset(dataset)
    if tuple(ds.image_shape) != (meta["image_height"], meta["image_width"]):
        raise ValueError(f"{dataset} has {ds.image_shape} px frames, the student reads {meta['image_height']}x{meta['image_width']}")
    g = boundary_grids(net, ds, state, grid, eps)
    return draw_boundary(g, out, f"state {state} (v = {g['speed']:.2f} m/s): admissible where the margin >= 0")


def draw_boundary(g: dict, out: str | Path, title: str, *, nominal_label: str = "logged u_nom") -> Path:
    """Draw the arrays of ``boundary_grids_at`` (frames beside the heat map) to ``out``; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = g["eps"]
    fig = plt.figure(figsize=(11, 4.2), constrained_layout=True)
    spec_grid = fig.add_gridspec(3, 2, width_ratios=[1, 1.6])
    for k, label in enumerate(("t-2D", "t-D", "t")):
        ax = fig.add_subplot(spec_grid[k, 0])
        ax.imshow(g["frames"][k])
        ax.set_title(label, fontsize=9)
        ax.axis("off")
    ax = fig.add_subplot(spec_grid[:, 1])
    margin = g["margin"]
    finite = np.isfinite(margin)
    extent = [g["omega"][0], g["omega"][-1], g["a"][0], g["a"][-1]]
    if finite.any():
        lim = float(np.percentile(np.abs(margin[finite]), 95)) or 1.0
        shown = np.where(finite, margin, lim)
        image = ax.imshow(shown, origin="lower", extent=extent, aspect="auto", cmap="RdBu", vmin=-lim, vmax=lim)
        fig.colorbar(image, ax=ax, label="teacher margin min_i (Lf h + Lg h u + alpha h), m/s^2")
        if (margin[finite] < 0).any() and (margin[finite] > 0).any():
            ax.contour(g["omega"], g["a"], shown, levels=[0.0], colors="k", linestyles="--", linewidths=1.2)
    else:
        ax.imshow(np.zeros_like(margin), origin="lower", extent=extent, aspect="auto", cmap="Greys", vmin=0, vmax=1)
        ax.text(0.5, 0.92, "no CBF row in view: every command admissible", transform=ax.transAxes, ha="center", fontsize=9)
    if (g["student_move"] > eps).any() and (g["student_move"] < eps).any():
        ax.contour(g["omega"], g["a"], g["student_move"], levels=[eps], colors="tab:orange", linewidths=1.8)
    lo, hi = g["box"]
    box_lines = [a for a in (lo[0], hi[0]) if g["a"][0] + 1e-9 < a < g["a"][-1] - 1e-9]
    for a in box_lines:
        ax.axhline(a, color="0.3", linestyle=":", linewidth=1.2)
    ax.plot([g["u_nom"][1]], [g["u_nom"][0]], marker="*", color="gold", markeredgecolor="k", markersize=14, linestyle="none")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="k", ls="--"), Line2D([], [], color="tab:orange"), Line2D([], [], marker="*", color="gold", mec="k", ls="none", ms=12)]
    labels = ["teacher: margin = 0", f"student: ||u^ - u|| = {eps:g}", nominal_label]
    if box_lines:
        handles.append(Line2D([], [], color="0.3", ls=":"))
        labels.append("realisable a at this v")
    ax.legend(
        handles,
        labels,
        loc="lower right",
        fontsize=8,
    )
    ax.set_xlabel("omega, rad/s")
    ax.set_ylabel("a, m/s^2")
    ax.set_title(title, fontsize=10)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


CURVE_PANELS = (
    ("held-out logged MSE, (command units)^2", (("val_logged_mse", "logged MSE", "-"),)),
    ("selection score (lower is better)", (("val_selection_score", "score", "-"),)),
    ("intervention precision / recall", (("val_precision", "precision", "-"), ("val_recall", "recall", "--"))),
    ("boundary IoU", (("val_boundary_iou", "IoU", "-"),)),
    ("visibility accuracy (dotted: majority class)", (("val_visibility_accuracy", "accuracy", "-"), ("val_visibility_majority", "majority", ":"))),
    ("at rest near an obstacle: share of states", (("val_logged_rest_creep_share", "creeps (a > label + 0.01)", "-"), ("val_logged_rest_yaw_share", "yaws (|omega - label| > 0.05)", "--"))),
)
"""(title, ((column, label, line style), ...)) of the curve panels besides the per-band visibility recall."""


def curves_figure(stages: list[tuple[str, Path]], out: str | Path, *, title: str = "") -> Path:
    """Draw the learning curves of one or more training stages (``curves.stages_of``: (label, metrics.csv)) to ``out``.

    x: the epoch, counted on over the stages (a DAgger round's epochs follow the stage before). Lines: the per-epoch
    held-out metrics (on the subsample when the CSV says so); a vertical dotted line and a ring: each stage's best
    epoch; a star: the final row (the best epoch on the full held-out set). Returns the path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from student_edge.curves import read_rows

    def value(r: dict, k: str) -> float:
        v = r.get(k, "")
        return float(v) if v not in ("", None) else np.nan

    fig, axes = plt.subplots(2, 4, figsize=(17, 7.5), constrained_layout=True)
    flat = axes.ravel()
    offset, colours = 0, plt.rcParams["axes.prop_cycle"].by_key()["color"]
    subsample_seen = False
    for s, (label, path) in enumerate(stages):
        rows = read_rows(path)
        epochs = [r for r in rows if r.get("row", "epoch") == "epoch"]
        finals = [r for r in rows if r.get("row") == "final"]
        if not epochs:
            continue
        subsample_seen |= any(r.get("held_out_set") == "subsample" for r in epochs)
        x = np.array([int(r["epoch"]) for r in epochs]) + offset
        best = int(epochs[-1]["best_epoch"]) + offset if epochs[-1].get("best_epoch") else None
        colour = colours[s % len(colours)]
        for ax, (panel, series) in zip(flat, CURVE_PANELS):
            for k, name, style in series:
                y = np.array([value(r, k) for r in epochs])
                if np.isfinite(y).any():
                    ax.plot(x, y, style, marker="o", ms=3.5, color=colour, label=f"{label}: {name}" if len(stages) > 1 else name)
                    if best is not None and np.isfinite(y[best - offset - 1]):
                        ax.plot([best], [y[best - offset - 1]], "o", ms=10, mfc="none", mec=colour)
                for f in finals:
                    if np.isfinite(value(f, k)):
                        ax.plot([int(f["epoch"]) + offset], [value(f, k)], "*", ms=13, color=colour, mec="k", ls="none",
                                label=f"{name}, best epoch on every held-out state")
            if best is not None:
                ax.axvline(best, color=colour, ls=":", lw=1)
        ax = flat[len(CURVE_PANELS)]
        bands = [k for k in epochs[0] if k.startswith("val_visibility_recall_")]
        for b, k in enumerate(bands):
            y = np.array([value(r, k) for r in epochs])
            if np.isfinite(y).any():
                ax.plot(x, y, ["-", "--", ":", "-."][s % 4], color=plt.cm.viridis(b / max(1, len(bands) - 1)),
                        label=k.removeprefix("val_visibility_recall_") + (f" ({label})" if len(stages) > 1 else ""))
        if best is not None:
            ax.axvline(best, color=colour, ls=":", lw=1)
        ax = flat[len(CURVE_PANELS) + 1]
        ax.plot(x, [value(r, "train_loss") for r in epochs], "-", marker="o", ms=3.5, color=colour, label=f"{label}: training loss" if len(stages) > 1 else "training loss")
        if best is not None:
            ax.axvline(best, color=colour, ls=":", lw=1)
        offset = int(x[-1])
    titles = [p for p, _ in CURVE_PANELS] + ["visibility recall per distance band, m", "training loss (weighted, per state)"]
    for ax, t in zip(flat, titles):
        ax.set_title(t, fontsize=10)
        if not ax.get_lines() or all(not np.isfinite(np.asarray(line.get_ydata(), dtype=float)).any() for line in ax.get_lines() if line.get_linestyle() != ":" or line.get_marker() not in ("None", None, "")):
            ax.text(0.5, 0.5, "no held-out state of this kind", transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4")
        if offset:
            ax.set_xlim(0.5, offset + 0.5)
        ax.set_xlabel("epoch" + (" (counted on over the stages)" if len(stages) > 1 else ""))
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    for ax in (flat[2], flat[3], flat[4], flat[5], flat[6]):
        ax.set_ylim(-0.03, 1.03)
    which = "a fixed subsample of the held-out states" if subsample_seen else "every held-out state"
    fig.suptitle((title + "\n" if title else "") + f"held-out metrics after each epoch on {which}; dotted line and ring: best epoch; star: best epoch on every held-out state", fontsize=10)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
