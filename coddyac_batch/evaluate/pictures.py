"""The pictures of an evaluation, PNG files drawn by matplotlib's Agg backend (no display):
rate against distortion, this codec's error over time, and where its bits go."""

from __future__ import annotations

from pathlib import Path

#: Each method's colour in every picture (matplotlib's default cycle, fixed per method so that a
#: method keeps its colour whichever others were measured).
COLOURS = {"coddyac": "#1f77b4", "paper": "#ff7f0e", "draco": "#2ca02c", "zstd": "#d62728"}
#: The archive's parts, bottom to top, and their colours.
PARTS = {"basis": "#1f77b4", "mean": "#aec7e8", "residuals": "#ff7f0e", "connectivity": "#2ca02c",
         "order": "#98df8a", "other": "#7f7f7f"}
SIZE = (8.0, 5.0)  # inches
DPI = 100


def _figure():
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    return plt, *plt.subplots(figsize=SIZE, dpi=DPI)


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)
    return path


def rate_distortion(results: dict, path: Path) -> Path:
    """bpvf against KG error, log-log, one curve per method (a lossless method, KG 0, as a
    horizontal line)."""
    plt, fig, ax = _figure()
    for method, colour in COLOURS.items():
        points = sorted((p for p in results["points"] if p["method"] == method), key=lambda p: p["kg"])
        if not points:
            continue
        if all(p["kg"] == 0 for p in points):
            ax.axhline(points[0]["bpvf"], color=colour, linestyle="--", label=f"{method} (lossless)")
            continue
        ax.plot([p["kg"] for p in points], [p["bpvf"] for p in points], "o-", color=colour, label=method)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("KG error (%)")
    ax.set_ylabel("bits per vertex per frame (whole archive)")
    ax.set_title(f"Rate against distortion: {Path(results['input']['path']).name}, "
                 f"{results['input']['frames']} frames x {results['input']['vertices']} vertices")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return _save(plt, fig, path)


def error_over_time(results: dict, path: Path) -> Path:
    """This codec's per-frame RMS (solid) and largest (dashed) vertex error at each target."""
    plt, fig, ax = _figure()
    cmap = plt.get_cmap("viridis")
    runs = results["frames_error"]
    for k, run in enumerate(runs):
        colour = cmap(k / max(1, len(runs) - 1))
        ax.plot(run["rms"], color=colour, label=f"KG {run['target_kg']:g}: RMS")
        ax.plot(run["max"], color=colour, linestyle="--", label=f"KG {run['target_kg']:g}: largest")
    ax.set_yscale("log")
    ax.set_xlabel("frame")
    ax.set_ylabel("vertex error (input units)")
    ax.set_title("Error over time (coddyac)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small", ncol=2)
    return _save(plt, fig, path)


def bit_parts(results: dict, path: Path) -> Path:
    """This codec's archive at each target, its parts stacked (bits per vertex per frame)."""
    plt, fig, ax = _figure()
    vertex_frames = results["input"]["frames"] * results["input"]["vertices"]
    labels = [f"KG {run['target_kg']:g}" for run in results["parts"]]
    bottom = [0.0] * len(labels)
    for part, colour in PARTS.items():
        heights = [run[part] / vertex_frames for run in results["parts"]]
        ax.bar(labels, heights, bottom=bottom, color=colour, label=part)
        bottom = [b + h for b, h in zip(bottom, heights)]
    ax.set_ylabel("bits per vertex per frame")
    ax.set_title("Where the bits are (coddyac)")
    ax.legend()
    return _save(plt, fig, path)


def draw_all(results: dict, out: Path) -> list[Path]:
    """Every picture of ``results`` into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    return [rate_distortion(results, out / "rate_distortion.png"),
            error_over_time(results, out / "error_over_time.png"),
            bit_parts(results, out / "bit_parts.png")]
