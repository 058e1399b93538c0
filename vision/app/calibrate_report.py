"""The calibration report: per-view RMS, corner coverage over the image, residual vectors (matplotlib).

``write_report(result, out)`` writes into the folder ``out``:

* ``per_view_rms.png``: bar chart of each used view's RMS reprojection error (px),
  with the overall RMS; a view far above the rest is a blurred or misdetected one.
* ``coverage.png``: heat map of the detected corners over the image, the 3 x 3
  regions of the coverage check and the number of views in each.
* ``residuals.png``: every corner's residual (detected minus reprojected) as an
  arrow at its position, magnified; structure in the arrows (a swirl, a radial
  pattern near the edges) means the distortion model is too simple.
* ``calibration.json``: the numbers (:meth:`CalibrationResult.summary` plus per-view RMS).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fidtrack.vision.camera.calibration import (
    REGION_NAMES,
    CalibrationResult,
    region_view_counts,
)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_coverage(views, size, path: str | Path) -> Path:
    """Heat map of the views' detected corners over a ``size = (W, H)`` image with the 3 x 3 regions and
    the number of views in each (written also when the calibration is refused)."""
    plt = _plt()
    W, H = size
    uv = np.vstack([v.corners for v in views]) if views else np.zeros((0, 2))
    fig, ax = plt.subplots(figsize=(7, 7 * H / W + 0.6))
    hist, _, _ = np.histogram2d(uv[:, 0], uv[:, 1], bins=(32, max(1, round(32 * H / W))),
                                range=((-0.5, W - 0.5), (-0.5, H - 0.5)))
    im = ax.imshow(hist.T, extent=(-0.5, W - 0.5, H - 0.5, -0.5), cmap="magma", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="detected corners per cell", fraction=0.04)
    counts = region_view_counts(views, (W, H))
    for k in (1, 2):
        ax.axvline(k * W / 3 - 0.5, color="c", lw=0.8)
        ax.axhline(k * H / 3 - 0.5, color="c", lw=0.8)
    for r in range(9):
        cx, cy = (r % 3 + 0.5) * W / 3, (r // 3 + 0.5) * H / 3
        ax.text(cx, cy, f"{REGION_NAMES[r]}\n{counts[r]} views", color="c", ha="center", va="center", fontsize=8)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_title(f"coverage: {len(uv)} corners from {len(views)} views")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def residual_figure(uv, res, size, rms: float):
    """The residual map of ``residuals.png``: one arrow per corner, scaled up, coloured by its length.

    The title is on two lines (both within the figure) and the RMS in the plot's top-left corner, clear of the
    colour bar.

    Parameters
    ----------
    uv : (N, 2) array, the detected corners, pixels.
    res : (N, 2) array, detected minus reprojected, pixels.
    size : (width, height) of the image, pixels.
    rms : float, the calibration's RMS reprojection error, pixels.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _plt()
    W, H = size
    mag = np.linalg.norm(res, axis=1)
    scale = 0.04 * W / max(float(np.percentile(mag, 99)), 1e-9)
    fig, ax = plt.subplots(figsize=(7.5, 7 * H / W + 1.0))
    q = ax.quiver(uv[:, 0], uv[:, 1], res[:, 0] * scale, res[:, 1] * scale, mag, angles="xy", scale_units="xy",
                  scale=1, cmap="viridis", width=0.002)
    fig.colorbar(q, ax=ax, label="residual (px)", fraction=0.04)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"residuals (detected - reprojected)\narrows x{scale:.0f}, image axes (y down)")
    ax.text(0.015, 0.985, f"RMS {rms:.3f} px", transform=ax.transAxes, ha="left", va="top",
            bbox={"facecolor": "white", "edgecolor": "0.6", "alpha": 0.9}, gid="rms")
    fig.tight_layout()
    return fig


def write_report(result: CalibrationResult, out: str | Path, extra: dict | None = None) -> list[Path]:
    """Write the report's figures and ``calibration.json`` into ``out``; returns the files written."""
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    W, H = result.width, result.height
    names = [v.name or f"view {i}" for i, v in enumerate(result.views)]
    files = []

    fig, ax = plt.subplots(figsize=(max(6.0, 0.18 * len(names) + 2), 3.6))
    ax.bar(np.arange(len(names)), result.per_view_rms, color="#4a7ab5")
    ax.axhline(result.rms, color="k", ls="--", lw=1, label=f"overall RMS {result.rms:.3f} px")
    ax.set_xticks(np.arange(len(names)))
    ax.set_xticklabels(names, rotation=90, fontsize=6)
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_title(f"per-view RMS, {len(names)} views, model {result.model}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    files.append(out / "per_view_rms.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    files.append(write_coverage(result.views, (W, H), out / "coverage.png"))
    counts = region_view_counts(result.views, (W, H))
    uv = np.vstack([v.corners for v in result.views])

    fig = residual_figure(uv, np.vstack(result.residuals), (W, H), result.rms)
    files.append(out / "residuals.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    doc = {**result.summary(), "per_view_rms_px": dict(zip(names, map(float, result.per_view_rms))),
           "views_per_region": dict(zip(REGION_NAMES, counts.tolist())), **(extra or {})}
    files.append(out / "calibration.json")
    files[-1].write_text(json.dumps(doc, indent=1))
    return files
