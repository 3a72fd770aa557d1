"""The figures of the tables and the ablation, as PNG files (matplotlib, Agg backend, no display).

Each function takes plain data (lists and dicts, no records) and a path, writes one PNG and
returns its path.
"""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullLocator  # noqa: E402


def _save(fig, path: str) -> str:
    from harness.files import replacing
    with replacing(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def normalised(points: list[tuple[float, float | None]]) -> list[tuple[float, float]]:
    """(x, y) points with y divided by the curve's best y; points without y are dropped."""
    pts = [(x, y) for x, y in points if y is not None and math.isfinite(y)]
    best = max((y for _, y in pts), default=0.0)
    return [(x, y / best) for x, y in pts] if best > 0 else []


def fps_vs_grid(panels: dict[str, dict[str, list[tuple[float, float | None]]]], path: str, title: str) -> str:
    """One panel per scene: fps against grid size n (log axis), every curve divided by its best.

    panels: scene -> {curve label -> [(n, fps or None), ...]}; a label starting with 'ours' is
    drawn solid and thick, the paper's dashed.
    """
    names = list(panels)
    cols = min(4, max(1, len(names)))
    rows = max(1, math.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names):
        ticks = sorted({x for pts in panels[name].values() for x, _ in pts})
        for label, pts in panels[name].items():
            norm = normalised(pts)
            if not norm:
                continue
            xs, ys = zip(*norm)
            ours = label.startswith("ours")
            ax.plot(xs, ys, marker="o" if ours else ".", linestyle="-" if ours else "--",
                    linewidth=2.2 if ours else 1.1, label=label, zorder=3 if ours else 2)
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("grid n (n x n x n)", fontsize=8)
        ax.set_ylabel("fps / best fps", fontsize=8)
        ax.set_ylim(0, 1.08)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, loc="lower center")
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def speed_accuracy(points: list[dict], front: list[int], path: str, title: str, *, xlabel: str = "fps",
                   ylabel: str = "SSIM", logx: bool = True) -> str:
    """A scatter of speed (x) against accuracy (y) with the Pareto front joined and ringed.

    points: dicts with x, y, label (annotated beside the point) and optional group (the colour);
    front: indices into points of the non-dominated ones.
    """
    fig, ax = plt.subplots(figsize=(7.0, 4.6))
    groups = sorted({p.get("group", "") for p in points})
    cmap = plt.get_cmap("tab10")
    for gi, g in enumerate(groups):
        sel = [p for p in points if p.get("group", "") == g]
        ax.scatter([p["x"] for p in sel], [p["y"] for p in sel], s=22, color=cmap(gi % 10), label=g or None, zorder=3)
    for p in points:
        ax.annotate(p.get("label", ""), (p["x"], p["y"]), fontsize=6, xytext=(3, 2), textcoords="offset points")
    if front:
        fr = sorted((points[i] for i in front), key=lambda p: p["x"])
        ax.plot([p["x"] for p in fr], [p["y"] for p in fr], color="black", linewidth=1.2, zorder=2,
                label="Pareto front")
        ax.scatter([p["x"] for p in fr], [p["y"] for p in fr], s=90, facecolors="none", edgecolors="black", zorder=4)
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    if groups != [""] or front:
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _save(fig, path)


def fps_vs_build(points: dict[str, list[tuple[str, float, float]]], path: str, title: str) -> str:
    """Whitted fps against build milliseconds (both log), one colour per structure, each point named
    by its scene and each scene's structures joined by a thin line.

    points: structure -> [(scene, build ms, fps), ...].
    """
    fig, ax = plt.subplots(figsize=(7.0, 4.6))
    cmap = plt.get_cmap("tab10")
    by_scene: dict[str, list[tuple[float, float]]] = {}
    for gi, (name, pts) in enumerate(points.items()):
        ax.scatter([p[1] for p in pts], [p[2] for p in pts], s=24, color=cmap(gi % 10), label=name, zorder=3)
        for scene, x, y in pts:
            ax.annotate(scene, (x, y), fontsize=5, xytext=(3, 2), textcoords="offset points")
            by_scene.setdefault(scene, []).append((x, y))
    for pts in by_scene.values():
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], color="grey", linewidth=0.5, zorder=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("build ms")
    ax.set_ylabel("Whitted fps")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _save(fig, path)
