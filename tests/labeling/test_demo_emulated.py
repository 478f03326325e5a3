"""The demo end to end on emulated flights (real emulator and recorder processes, real sockets):
the dataset is built, exported, and its collision labels agree with the emulator's truth."""

from __future__ import annotations

import io
import json
from pathlib import Path

import datasets
import pandas as pd
import pyarrow.parquet as pq
import pytest
from rich.console import Console

from dronet_collect.demo import (
    DemoSettings,
    FlightResult,
    collision_agreement,
    plan_flights,
    run_demo,
)
from labeling.hub import HF_SPLITS
from tests.faults.sensor_labels import judge_on_logged_tof


@pytest.mark.slow
def test_demo_builds_a_dataset_whose_labels_match_the_truth(tmp_path: Path) -> None:
    settings = DemoSettings(
        tmp_path / "demo", n_acquisitions=2, duration_s=16.0, time_scale=2.0, parallel=2
    )
    buffer = io.StringIO()
    outcome = run_demo(settings, Console(file=buffer, width=140))
    out = buffer.getvalue()
    assert "dronet-collect browse" in out
    root = tmp_path / "demo"
    assert sorted(p.name for p in (root / "sessions").glob("*.mcap")) == sorted(
        f"{f.acquisition_id}.mcap" for f in plan_flights(settings)
    )
    manifest = json.loads((root / "dataset" / "manifest.json").read_text())
    assert all(i["emulated"] for i in manifest["inputs"])
    assert (root / "pulp-dronet" / "acquisition1" / "labels_partitioned.csv").exists()
    # the Hugging Face way: the manifest's non-empty splits, each with its rows
    loaded = datasets.load_dataset(str(root / "dataset"), cache_dir=str(tmp_path / "hf-cache"))
    expected = {HF_SPLITS[s]: c["total"] for s, c in manifest["counts"].items() if c["total"]}
    assert {name: split.num_rows for name, split in loaded.items()} == expected
    first = next(iter(loaded.values()))[0]["image"]
    assert first.mode == "L" and first.size in ((324, 244), (200, 200))

    results = [
        FlightResult(
            f,
            root / "sessions" / f"{f.acquisition_id}.mcap",
            root / "truth" / f.acquisition_id,
            0,
            "",
        )
        for f in plan_flights(settings)
    ]
    scores = collision_agreement(outcome, results)
    assert scores["frames"].sum() >= 50, scores
    # Labels are judged on the ToF the STM32 logged within 25 ms of each frame's true exposure,
    # as the fault matrix judges them: the emulated VL53L1x holds each reading 50 ms, so at an
    # object's edge the logged range lags the geometry and a label against range_true_mm can
    # be "wrong" while following the sensor, as it must. Tolerance 0 on the frames with one logged
    # label.
    data = pq.read_table(
        root / "dataset" / "data", columns=["acquisition_id", "tick", "collision", "copy_index"]
    ).to_pandas()
    data = data[data["copy_index"] == 0]
    judged = wrong = ambiguous = 0
    for result in results:
        truth = pd.read_parquet(result.truth / "frames.parquet", columns=["tick", "exposure_ns"])
        ours = data[data["acquisition_id"].astype(str) == result.flight.acquisition_id]
        labelled = ours.merge(truth.drop_duplicates("tick"), on="tick", how="inner")
        samples = pd.read_parquet(result.truth / "samples.parquet")
        j = judge_on_logged_tof(labelled, samples, outcome.config.collision)
        judged, wrong, ambiguous = judged + j.judged, wrong + j.wrong, ambiguous + j.ambiguous
    print(f"demo labels on the logged ToF: {judged} judged, {wrong} wrong, {ambiguous} ambiguous")
    assert judged >= 50 and ambiguous <= 0.2 * (judged + ambiguous), (judged, ambiguous)
    assert wrong == 0, (wrong, judged, ambiguous, scores)
    truth = pd.read_parquet(results[0].truth / "frames.parquet")
    assert {"tick", "range_true_mm"} <= set(truth.columns)
