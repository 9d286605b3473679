"""Pictures people would rather look at than read: terrain-map previews (matplotlib, headless)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from planner.terrain import TerrainMap


def save_map_preview(terrain: TerrainMap, path: str | os.PathLike[str]) -> Path:
    """Write a PNG with four panels: elevation, roughness, slope, and the obstacle / unsafe-landing classes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    x0, x1, y0, y1 = terrain.grid.extent
    extent = (x0, x1, y0, y1)
    classes = np.zeros(terrain.shape, dtype=np.int8)  # 0 unobserved, 1 free, 2 unsafe landing, 3 obstacle
    classes[terrain.observed] = 1
    classes[terrain.observed & terrain.unsafe_landing] = 2
    classes[terrain.obstacle] = 3
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, axes = plt.subplots(2, 2, figsize=(11, 2.2 + 9 * min(max(aspect, 0.25), 1.2)), constrained_layout=True)
    panels = [
        (terrain.elevation, "elevation h (m)", "terrain"),
        (terrain.roughness, "roughness r = IQR of z (m)", "magma"),
        (terrain.slope, "slope (deg)", "viridis"),
    ]
    for ax, (layer, title, cmap) in zip(axes.flat, panels, strict=False):
        image = ax.imshow(layer, origin="lower", extent=extent, cmap=cmap, interpolation="nearest")
        fig.colorbar(image, ax=ax, shrink=0.8)
        ax.set_title(title)
    labels = ["unobserved", "free", "unsafe landing", "obstacle"]
    cmap = ListedColormap(["#bdbdbd", "#4caf50", "#ffb300", "#c62828"])
    ax = axes.flat[3]
    image = ax.imshow(classes, origin="lower", extent=extent, cmap=cmap, vmin=-0.5, vmax=3.5, interpolation="nearest")
    bar = fig.colorbar(image, ax=ax, shrink=0.8, ticks=range(4))
    bar.ax.set_yticklabels(labels)
    ax.set_title("classes")
    for ax in axes.flat:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    source = terrain.metadata.get("source", "")
    fig.suptitle(f"{source}: {terrain.shape[0]} x {terrain.shape[1]} cells at {terrain.resolution} m")
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
