"""The trainer-read and torch-loader benchmarks run end to end at a tiny size (no timing is
asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from labeling.build.config import BuildConfig, OutputConfig
from labeling.build.pipeline import build_dataset
from labeling.export.pulp_dronet import export_pulp_dronet
from tests.fixtures.mcap_factory import write_session

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_trainer_read.py"


@pytest.mark.slow
def test_trainer_read_reads_the_same_images_from_both_layouts(tmp_path: Path) -> None:
    write_session(tmp_path / "sessions", 2, n_frames=40)
    dataset, pixels, pulp = tmp_path / "dataset", tmp_path / "pixels", tmp_path / "pulp"
    build_dataset(tmp_path / "sessions", dataset, BuildConfig(), workers=1, show_progress=False)
    with_pixels = BuildConfig(output=OutputConfig(pixels=True))
    build_dataset(tmp_path / "sessions", pixels, with_pixels, workers=1, show_progress=False)
    n_images = export_pulp_dronet(dataset, pulp).n_images
    args = ["--quick", "--dataset", str(dataset), "--pixels", str(pixels), "--pulp", str(pulp)]
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"Trainer read: {n_images:,} images" in proc.stdout
    assert proc.stdout.count("frames/s") == 8  # 4 variants x (ours, baseline)
    manifest = json.loads((dataset / "manifest.json").read_text())
    assert n_images == sum(int(c["total"]) for c in manifest["counts"].values())


@pytest.mark.slow
def test_torch_loader_bench_runs_both_layouts(tmp_path: Path) -> None:
    pytest.importorskip("torch", reason="the torch extra is not installed")
    write_session(tmp_path / "sessions", 3, n_frames=30)
    dataset, pixels, pulp = tmp_path / "dataset", tmp_path / "pixels", tmp_path / "pulp"
    build_dataset(tmp_path / "sessions", dataset, BuildConfig(), workers=1, show_progress=False)
    with_pixels = BuildConfig(output=OutputConfig(pixels=True))
    build_dataset(tmp_path / "sessions", pixels, with_pixels, workers=1, show_progress=False)
    export_pulp_dronet(dataset, pulp)
    args = ["--quick", "--dataset", str(dataset), "--pixels", str(pixels), "--pulp", str(pulp)]
    proc = subprocess.run(
        [sys.executable, str(SCRIPT.with_name("bench_torch_loader.py")), *args],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((dataset / "manifest.json").read_text())
    assert f"the train split, {manifest['counts']['train']['total']:,} frames" in proc.stdout
    assert proc.stdout.count("frames/s") == 6  # num_workers 0 and 2 x 3 readers
