"""The top-down map PNG of a reconstruction: points, walls, footprints, camera path, free space (W, m).

Each footprint is labelled with its name (``obstacle_K``, as in scene.yaml and the report), its height and, for
footprints from dense depth, the share of its perimeter that was seen; a footprint whose back was inferred
(reconstruct.obstacles.completion.sweep_behind) is hatched with a dashed edge.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def draw_map(path: Path, points: np.ndarray, camera_centers: np.ndarray, geometry: dict, free_space: np.ndarray, title: str = "") -> Path:
    """Write the map to ``path`` (PNG).

    Args:
        points: (P, 3) sparse points in W, m (coloured by height).
        camera_centers: (N, 3) registered camera centres in W, m, in video order.
        geometry: the obstacles stage's geometry.json content.
        free_space: boolean free-space mask on the geometry's grid (row 0 = lowest y).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = geometry["grid"]
    rows, cols = grid["shape"]
    extent = (grid["x0"], grid["x0"] + cols * grid["cell_m"], grid["y0"], grid["y0"] + rows * grid["cell_m"])
    fig, ax = plt.subplots(figsize=(8, 7), dpi=120)
    ax.imshow(np.where(free_space, 1.0, np.nan), origin="lower", extent=extent, cmap="Greens", vmin=0, vmax=2.5, alpha=0.6, interpolation="nearest")
    keep = (points[:, 2] > -0.5) & (points[:, 2] < 3.0)
    sc = ax.scatter(points[keep, 0], points[keep, 1], c=points[keep, 2], s=0.8, cmap="viridis", vmin=0.0, vmax=2.0, linewidths=0)
    fig.colorbar(sc, ax=ax, shrink=0.6, label="point height above floor, m")
    boundary = np.asarray(geometry["boundary"])
    ax.plot(*np.vstack([boundary, boundary[:1]]).T, color="green", lw=1.2, label="navigable boundary")
    for k, wall in enumerate(geometry["walls"]):
        ax.plot([wall["p1"][0], wall["p2"][0]], [wall["p1"][1], wall["p2"][1]], color="black", lw=3, label="walls" if k == 0 else None)
    inferred_label = True
    for k, ob in enumerate(geometry["obstacles"]):
        fp = np.asarray(ob["footprint"])
        inferred = bool(ob.get("back_inferred"))
        ax.fill(*fp.T, facecolor="tab:red", edgecolor="darkred", alpha=0.45, hatch="///" if inferred else None, linestyle="--" if inferred else "-",
                label="obstacle footprints" if k == 0 else None)
        if inferred and inferred_label:
            ax.fill([], [], facecolor="tab:red", edgecolor="darkred", alpha=0.45, hatch="///", linestyle="--", label="back inferred (not seen)")
            inferred_label = False
        c = fp.mean(axis=0)
        text = f"obstacle_{k}\n{ob['height']:.2f} m"
        if ob.get("top_seen") is False:
            text = text.replace(" m", "+ m (top unseen)", 1)
        if ob.get("observed_share") is not None:
            text += f", seen {100 * ob['observed_share']:.0f} %"
        ax.text(c[0], c[1], text, ha="center", va="center", fontsize=6)
    ax.plot(camera_centers[:, 0], camera_centers[:, 1], "-", color="tab:blue", lw=1, label="camera path")
    ax.plot(camera_centers[:1, 0], camera_centers[:1, 1], "o", color="tab:blue")
    ax.set_aspect("equal")
    ax.set_xlabel("x_W, m")
    ax.set_ylabel("y_W, m")
    observed = geometry.get("observed")
    if observed is not None:
        title = (title or "reconstruction, top view") + f"\nboundary seen {100 * observed['boundary_share']:.0f} %"
    ax.set_title(title or "reconstruction, top view", fontsize=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=7)  # below the map: inside, it hid obstacles
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
