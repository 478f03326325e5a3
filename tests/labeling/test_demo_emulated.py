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
    # At most one label per flight may disagree with the truth: a frame whose exposure falls
    # within a few ms of a range crossing 2000 mm can flip under load (seen once in 75 frames,
    # load 8 on 2 cores); the fault matrix (tests/faults) allows the same.
    wrong = scores["frames"] - scores["agree"]
    assert int(wrong.max()) <= 1 and int(wrong.sum()) <= 0.03 * int(scores["frames"].sum()), scores
    truth = pd.read_parquet(results[0].truth / "frames.parquet")
    assert {"tick", "range_true_mm"} <= set(truth.columns)
