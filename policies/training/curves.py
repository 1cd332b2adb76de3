"""Training curves as PNG: one panel per group of logged series, x = epoch or iteration."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


def plot_curves(history: dict[str, list[float]], path: str | Path, panels: Sequence[tuple[str, Sequence[str]]],
                xlabel: str = "epoch", title: str = "") -> None:
    """Draw ``panels`` (title, keys of ``history``) side by side and save to ``path`` (replaced)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (name, keys) in zip(axes[0], panels):
        for key in keys:
            ys = history.get(key, [])
            if ys:
                ax.plot(range(1, len(ys) + 1), ys, label=key, marker="." if len(ys) < 40 else None)
        ax.set_title(name)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
