"""The demo end to end on emulated flights (real emulator and recorder processes, real sockets):
the dataset is built, exported, and its collision labels agree with the emulator's truth."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pandas as pd
import pytest
from rich.console import Console

from collector.demo import (
    DemoSettings,
    FlightResult,
    collision_agreement,
    plan_flights,
    run_demo,
)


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
    # A frame whose exposure falls within a few ms of the range crossing 2000 mm can get the
    # other label when the sync is off by that much, which happens on a loaded machine (seen:
    # 1 of 75 and 2 of 182 frames at load 8 on 2 cores, none when idle): allow 3 %.
    share = scores["agree"].sum() / scores["frames"].sum()
    assert share >= 0.97, scores
    truth = pd.read_parquet(results[0].truth / "frames.parquet")
    assert {"tick", "range_true_mm"} <= set(truth.columns)
