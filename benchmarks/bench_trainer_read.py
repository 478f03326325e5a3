"""Trainer read: frames/s decoded to numpy from our Parquet dataset against the PULP-Dronet v3
folder layout read the way its loader reads it. Target: >= 3x.

Both sides hold the same images: ``dronet-collect build`` of 36 acquisitions (the 9 emulated
flights of bench_build_scale.py, each replicated 4 times under new ids) and its
``dronet-collect export --format pulp-dronet``, made once and cached under
``benchmarks/cache/trainer-read/``. Each image ends as the network's input, a 200x200 uint8 array
(PULP-Dronet's ``CenterCrop(200)``; augmented copies are 200x200 already).

- baseline, PULP-Dronet (``utility.DronetDatasetV3``, read from pulp-platform/pulp-dronet, not
  copied): per acquisition folder ``pd.read_csv(labels_partitioned.csv)``, then per image
  ``open(path, 'rb')`` + ``PIL.Image.open`` + ``.load()``, then ``np.asarray`` and the crop;
- ours, JPEG column: ``labeling.reader.iter_training_batches`` over
  ``data/split=*/*.parquet`` (record batches of 256 rows, ``cv2.imdecode(..., IMREAD_GRAYSCALE)``
  per image, then the crop, on ``threads`` threads);
- ours, pixels column: the same reader on the same rows built with ``build --pixels`` (the
  decoded 200x200 network input stored raw): one (n, 200, 200) view per record batch, no decode.

Rows: one thread each (a plain loop, as one ``DataLoader`` worker runs it); 2 threads each (cv2
and Pillow both release the GIL while decoding); and, with unequal parallelism said so, our one
thread against PULP-Dronet with 2 worker processes (its ``DataLoader(num_workers=2)``: arrays
pickled back to the parent). Each variant: one warm-up pass (page cache), then the best of 3.
The pixels rows read ~6x the bytes of the JPEG rows (see the sizes printed).

    .venv/bin/python benchmarks/bench_trainer_read.py [--quick] [--dataset D --pixels P --pulp E]
"""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from _flights import CACHE, DRONET, write_result
from bench_build_scale import replicate, seed_recordings
from PIL import Image

from labeling.reader import iter_training_batches

TARGET_X = 3.0
CROP = 200
READ_DIR = CACHE / "trainer-read"
N_ACQUISITIONS = 36


def center_crop(image: np.ndarray) -> np.ndarray:
    height, width = image.shape[:2]
    top, left = round((height - CROP) / 2), round((width - CROP) / 2)
    return image[top : top + CROP, left : left + CROP]


# ----------------------------------------------------------------- PULP-Dronet folder layout
def pulp_paths(root: Path) -> list[str]:
    paths: list[str] = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and "acquisition" in p.name):
        table = pd.read_csv(folder / "labels_partitioned.csv")
        paths += (str(folder / "images") + os.sep + table["filename"]).tolist()
    return paths


def pil_load(path: str) -> np.ndarray:
    with open(path, "rb") as stream:  # noqa: PTH123 -- the loader's own way
        image = Image.open(stream)
        image.load()
    return center_crop(np.asarray(image))


def read_pulp(root: Path, pool: Executor | None) -> int:
    paths = pulp_paths(root)
    arrays = pool.map(pil_load, paths, chunksize=32) if pool else map(pil_load, paths)
    return sum(1 for a in arrays if a.shape == (CROP, CROP))


# ------------------------------------------------------------------------------ our Parquet
def read_parquet(dataset: Path, threads: int) -> int:
    """Every row's network input through the product's reader (pixels column when stored)."""
    n = 0
    for batch in iter_training_batches(dataset, threads=threads, batch_rows=256):
        assert batch.images.shape[1:] == (CROP, CROP)
        n += len(batch.images)
    return n


def cached_dataset() -> tuple[Path, Path, Path]:
    """Build (with and without --pixels) and export 36 replicated acquisitions once."""
    dataset, pixels, pulp = READ_DIR / "dataset", READ_DIR / "dataset-pixels", READ_DIR / "pulp"
    for out, extra in ((dataset, []), (pixels, ["--pixels"])):
        if not (out / "manifest.json").is_file():
            sessions, _ = replicate(seed_recordings(), N_ACQUISITIONS)
            run = [DRONET, "build", str(sessions), "--out", str(out), "--overwrite", *extra]
            subprocess.run([*run, "--no-progress"], check=True, stdout=subprocess.DEVNULL)
    if not (pulp / "acquisitions.csv").is_file():
        run = [DRONET, "export", str(dataset), "--out", str(pulp), "--overwrite"]
        subprocess.run(run, check=True, stdout=subprocess.DEVNULL)
    return dataset, pixels, pulp


def size_mb(root: Path, pattern: str) -> float:
    return sum(p.stat().st_size for p in root.glob(pattern)) / 1e6


def best_rate(read: Callable[[], int], repeats: int = 3) -> tuple[float, int]:
    n = read()  # warm-up: page cache, imports, first-use costs
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        assert read() == n
        best = min(best, time.perf_counter() - start)
    return n / best, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, help="a built dataset (default: made once)")
    parser.add_argument("--pixels", type=Path, help="the same built with --pixels")
    parser.add_argument("--pulp", type=Path, help="the PULP-Dronet export of --dataset")
    parser.add_argument("--quick", action="store_true", help="one pass each, no results file")
    args = parser.parse_args()
    if args.dataset and args.pixels and args.pulp:
        dataset, pixels, pulp = args.dataset, args.pixels, args.pulp
    else:
        dataset, pixels, pulp = cached_dataset()
    cv2.setNumThreads(1)
    repeats = 1 if args.quick else 3
    rows = []
    # (row label, ours: dataset + threads, PULP-Dronet: pool factory)
    variants: list[tuple[str, Path, int, Callable[[], Executor | None]]] = [
        ("1 thread each, ours JPEG column", dataset, 1, lambda: None),
        ("1 thread each, ours pixels column", pixels, 1, lambda: None),
        ("2 threads each, ours JPEG column", dataset, 2, lambda: ThreadPoolExecutor(2)),
        (
            "UNEQUAL: ours pixels 1 thread vs PULP-Dronet 2 processes (DataLoader num_workers=2)",
            pixels,
            1,
            lambda: ProcessPoolExecutor(2),
        ),
    ]
    for label, ours_dataset, threads, make_pulp in variants:
        pulp_pool = make_pulp()
        pulp_fps, n_pulp = best_rate(functools.partial(read_pulp, pulp, pulp_pool), repeats)
        ours_fps, n_ours = best_rate(
            functools.partial(read_parquet, ours_dataset, threads), repeats
        )
        if pulp_pool is not None:
            pulp_pool.shutdown()
        if n_pulp != n_ours:
            raise SystemExit(f"image counts differ: PULP-Dronet {n_pulp}, Parquet {n_ours}")
        rows.append((label, pulp_fps, ours_fps))
    n_files = len(list((dataset / "data").glob("split=*/*.parquet")))
    print(
        f"## Trainer read: {n_ours:,} images (originals 324x244 and augmented 200x200) to "
        f"200x200 uint8 arrays; {n_files} Parquet files vs {n_pulp:,} JPEG files"
    )
    print()
    print(
        f"Bytes read: PULP-Dronet JPEG files {size_mb(pulp, '*/images/*'):,.0f} MB; our Parquet "
        f"{size_mb(dataset, 'data/*/*.parquet'):,.0f} MB (JPEG column), "
        f"{size_mb(pixels, 'data/*/*.parquet'):,.0f} MB (with the pixels column)."
    )
    print()
    print(
        "| reading | ours (labeling.reader) | PULP-Dronet: PIL per file (baseline) "
        "| ratio | target |"
    )
    print("|---|---:|---:|---:|---:|")
    for label, pulp_fps, ours_fps in rows:
        print(
            f"| {label} | {ours_fps:,.0f} frames/s | {pulp_fps:,.0f} frames/s "
            f"| {ours_fps / pulp_fps:.2f}x | >= {TARGET_X:g}x |"
        )
    if args.quick:
        return
    write_result(
        "trainer_read",
        {
            "images": n_ours,
            "runs": [
                {"variant": t, "pulp_frames_per_s": p, "ours_frames_per_s": o, "ratio": o / p}
                for t, p, o in rows
            ],
        },
    )


if __name__ == "__main__":
    main()
