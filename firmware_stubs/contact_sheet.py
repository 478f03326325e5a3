"""Adapter. The contact sheet of ``docs/``: five frames each of three scenarios as the GAP8 sends
them, with the front ToF reading and the collision and yaw-rate labels."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from firmware_stubs.faults import Faults
from firmware_stubs.gap8 import FrameTruth, Gap8, Gap8Config, image_of
from firmware_stubs.world.drone import Drone

SHEET_SCENARIOS = (
    ("corridor-dark", "dark corridor, 0.5 m"),
    ("outdoor-bright", "bright outdoor, 1.5 m"),
    ("u-turn", "U-turn with obstacles, 1.0 m"),
)
PER_ROW = 5
SECONDS = 40.0


def _frames(scenario: str, seed: int) -> tuple[Drone, list[tuple[FrameTruth, np.ndarray]]]:
    drone = Drone(scenario, seed, Faults())
    gap8 = Gap8(drone, Gap8Config())
    out, entropy = [], bytearray()
    for write in gap8.pop_due(int(SECONDS * 1e9)):
        if write.is_header and write.truth is not None:  # order A: FF D9, final‖tick, header
            out.append((write.truth, image_of(write.data + bytes(entropy[:-8]) + b"\xff\xd9")))
            entropy.clear()
        elif write.data != b"\xff\xd9":
            entropy += write.data
    return drone, out


def _pick(frames: list[tuple[FrameTruth, np.ndarray]]) -> list[tuple[FrameTruth, np.ndarray]]:
    """Evenly spaced, but swap in the nearest obstacle and the hardest turn if there are any."""
    step = len(frames) // PER_ROW
    chosen = [frames[i * step + step // 2] for i in range(PER_ROW)]
    obstacles = [f for f in frames if f[0].ahead in ("object", "pedestrian")]
    turning = max(frames, key=lambda f: abs(f[0].yaw_rate_cmd))
    if obstacles:
        nearest = min(obstacles, key=lambda f: f[0].range_true_mm)
        if nearest not in chosen:
            chosen[1] = nearest
    if turning not in chosen:
        chosen[3] = turning
    return sorted(chosen, key=lambda f: f[0].seq)


def _label(drone: Drone, truth: FrameTruth, image: np.ndarray) -> np.ndarray:
    tof = drone.tof.reading_at(truth.exposure_ns)
    collision = int(tof.status == 0 and tof.range_mm < 2000)
    tile = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    band = np.zeros((38, tile.shape[1], 3), np.uint8)
    lines = (
        f"t={truth.exposure_ns / 1e9:5.1f}s ToF {tof.range_mm} mm st {tof.status}",
        f"collision {collision}  yaw {truth.yaw_rate_cmd:+.2f} ({truth.yaw_rate_cmd_dps:+.0f} dps)",
    )
    for i, text in enumerate(lines):
        cv2.putText(band, text, (4, 15 + 17 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                    (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
    return np.vstack([tile, band])


def draw_sheet(seed: int = 0) -> np.ndarray:
    rows = []
    for scenario, title in SHEET_SCENARIOS:
        drone, frames = _frames(scenario, seed)
        tiles = [_label(drone, t, img) for t, img in _pick(frames)]
        gap = np.full((tiles[0].shape[0], 4, 3), 40, np.uint8)
        row = np.hstack([x for tile in tiles for x in (tile, gap)][:-1])
        head = np.full((26, row.shape[1], 3), 25, np.uint8)
        cv2.putText(head, f"{scenario}: {title}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                    (120, 220, 255), 1, cv2.LINE_AA)  # fmt: skip
        rows.append(np.vstack([head, row]))
    sheet: np.ndarray = np.vstack(rows)
    return sheet


def main() -> None:
    parser = argparse.ArgumentParser(description="Draw the emulator's contact sheet (PNG).")
    parser.add_argument("out", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    ok, png = cv2.imencode(".png", draw_sheet(args.seed))
    if not ok:
        raise SystemExit("cannot encode the contact sheet")
    tmp = args.out.with_name(args.out.name + ".part")
    tmp.write_bytes(png.tobytes())
    tmp.replace(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
