"""Adapter. The yaw-rate histogram of a built dataset per split, drawn by OpenCV (640 x 360 PNG)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from labeling.build.split import SPLITS
from labeling.build.stats import Baselines, yaw_histogram
from labeling.errors import DatasetError

# The histogram is drawn with OpenCV (already loaded for the images): matplotlib took ~1.5 s
# of CPU per build (import + plot), as much as a thousand frames' worth of building.
_PLOT_SIZE = (640, 360)  # px, width x height (the former 6.4 x 3.6 in at 100 dpi)


_MARGIN = (62, 14, 14, 44)  # left, right, top, bottom


_FONT = cv2.FONT_HERSHEY_SIMPLEX


_INK = (40, 40, 40)  # BGR


_SPLIT_COLOURS = ((187, 170, 153), (119, 170, 221), (68, 68, 204))  # #9ab, #da7, #c44 as BGR


_X_RANGE = (-1.05, 1.05)


def _nice_step(top: float, ticks: int = 5) -> float:
    raw = max(top, 1.0) / ticks
    magnitude = 10.0 ** np.floor(np.log10(raw))
    return float(next(m * magnitude for m in (1, 2, 5, 10) if m * magnitude >= raw))


def _text(
    image: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.42, align: str = "left"
) -> None:
    (width, _), _ = cv2.getTextSize(text, _FONT, scale, 1)
    x = org[0] - (width if align == "right" else width // 2 if align == "centre" else 0)
    cv2.putText(image, text, (x, org[1]), _FONT, scale, _INK, 1, cv2.LINE_AA)


def plot_histogram(rows: pd.DataFrame, test: Baselines, path: Path) -> None:
    """The originals' yaw-rate histogram per split (steps), axes, legend and the test split's
    trivial baselines, as a PNG."""
    originals = rows.loc[~rows["augmented"]]
    histograms = []
    for split in SPLITS:
        counts, edges = yaw_histogram(
            originals.loc[originals["split"] == split, "yaw_rate"].to_numpy(dtype=np.float64)
        )
        histograms.append(counts)
    width, height = _PLOT_SIZE
    left, right, top, bottom = _MARGIN
    x0, x1, y0, y1 = left, width - right, top, height - bottom  # plot box, px
    step = _nice_step(max(int(c.max()) for c in histograms) * 1.05)
    y_top = step * max(1.0, np.ceil(max(int(c.max()) for c in histograms) * 1.05 / step))

    def px(x: float, y: float) -> tuple[int, int]:
        fx = (x - _X_RANGE[0]) / (_X_RANGE[1] - _X_RANGE[0])
        return round(x0 + fx * (x1 - x0)), round(y1 - y / y_top * (y1 - y0))

    image = np.full((height, width, 3), 255, dtype=np.uint8)
    for tick in (-1.0, -0.5, 0.0, 0.5, 1.0):
        x, _ = px(tick, 0.0)
        cv2.line(image, (x, y1), (x, y1 + 4), _INK, 1)
        _text(image, f"{tick:g}", (x, y1 + 17), align="centre")
    for i in range(int(y_top / step) + 1):
        _, y = px(0.0, i * step)
        cv2.line(image, (x0 - 4, y), (x0, y), _INK, 1)
        _text(image, f"{i * step:g}", (x0 - 7, y + 4), align="right")
    _text(
        image, "yaw-rate label (normalised, left > 0)", ((x0 + x1) // 2, height - 8), 0.45, "centre"
    )
    label = np.full((18, 60, 3), 255, dtype=np.uint8)
    _text(label, "frames", (30, 13), 0.45, "centre")
    image[(y0 + y1) // 2 - 30 : (y0 + y1) // 2 + 30, 2:20] = cv2.rotate(
        label, cv2.ROTATE_90_COUNTERCLOCKWISE
    )
    for counts, colour in zip(histograms, _SPLIT_COLOURS, strict=True):
        points: list[tuple[int, int]] = []
        for i, count in enumerate(counts.tolist()):  # where="mid" steps: flat over each bin
            points += [px(float(edges[i]), count), px(float(edges[i + 1]), count)]
        cv2.polylines(image, [np.array(points, dtype=np.int32)], False, colour, 2, cv2.LINE_AA)
    cv2.rectangle(image, (x0, y0), (x1, y1), _INK, 1)
    for i, (split, colour) in enumerate(zip(SPLITS, _SPLIT_COLOURS, strict=True)):
        y = y0 + 16 + 16 * i
        cv2.line(image, (x0 + 10, y - 4), (x0 + 34, y - 4), colour, 2, cv2.LINE_AA)
        _text(image, split, (x0 + 40, y))
    lines = [
        "test, trivial predictors",
        f"yaw 0: RMSE {test.rmse_always_zero_yaw:.3f}",
        f"coll. 0: acc {test.accuracy_always_no_collision:.3f}",
        f"coll. 1: acc {test.accuracy_always_collision:.3f}",
    ]
    box_w = max(cv2.getTextSize(t, _FONT, 0.38, 1)[0][0] for t in lines) + 12
    cv2.rectangle(image, (x1 - 8 - box_w, y0 + 6), (x1 - 8, y0 + 12 + 15 * len(lines)), _INK, 1)
    for i, line in enumerate(lines):
        _text(image, line, (x1 - 14, y0 + 20 + 15 * i), 0.38, "right")
    ok, png = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - encoding a small BGR array does not fail
        raise DatasetError(f"cannot encode the histogram {str(path)!r}")
    path.write_bytes(png.tobytes())
