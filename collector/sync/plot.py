"""Adapter. The sync residual histogram as a PNG (``inspect --plot``), written atomically."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import IO

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from collector.errors import RecordingError
from collector.sync.match import SyncMatch
from collector.sync.quality import SyncQuality, residuals_ms
from formats.atomic import write_atomically

SOFTWARE = "dronet-collect inspect"  # the PNG's Software text: a plot ``--plot`` may replace


def is_plot(path: Path) -> bool:
    """Is ``path`` a PNG an earlier ``inspect --plot`` wrote?"""
    try:
        with path.open("rb") as stream:
            head = stream.read(4096)
    except OSError:
        return False
    return head.startswith(b"\x89PNG") and SOFTWARE.encode() in head


def write_residual_histogram(
    path: Path, matches: Sequence[SyncMatch], quality: SyncQuality, title: str
) -> None:
    """Histogram of t_state − t_exposure (ms) over matched frames, with the quality figures."""
    residual = residuals_ms(matches)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    try:
        if residual.size:
            ax.hist(residual, bins=60, color="#3b6ea5")
        ax.set_xlabel("t_state − t_exposure (ms)")
        ax.set_ylabel("frames")
        ax.set_title(title)
        ax.text(
            0.01, 0.98,
            f"{quality.matched}/{quality.frames} matched, {quality.unmatched} unmatched\n"
            f"latency {quality.latency_ms:.1f} ms ({quality.latency_source}), "
            f"drift {quality.drift_ppm:+.0f} ppm\n"
            f"|residual| p50 {quality.residual_p50_ms:.2f} ms, "
            f"p99 {quality.residual_p99_ms:.2f} ms",
            transform=ax.transAxes, va="top", fontsize=8,
        )  # fmt: skip
        buffer = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buffer, format="png", metadata={"Software": SOFTWARE})
    finally:
        plt.close(fig)
    data = buffer.getvalue()

    def write(stream: IO[bytes]) -> None:
        stream.write(data)

    try:
        write_atomically(path, write)
    except OSError as err:
        raise RecordingError(
            f"cannot write --plot {str(path)!r} ({err.strerror or err}); choose a file in an "
            "existing, writable folder"
        ) from err
