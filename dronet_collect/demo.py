"""Adapter. ``dronet-collect demo``: emulate and record flights, build, export, score, summarise::

DIR/sessions/<acq>.mcap  DIR/truth/<acq>/  DIR/logs/  DIR/dataset/  DIR/pulp-dronet/
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from rich.console import Console
from rich.table import Table

from collector.errors import RecordingError
from dronet_collect.flights import (
    EmulatedFlightError,
    start_emulator,
    start_recorder,
    stop_process,
    wait_until_recording,
)
from firmware_stubs.world.scenarios import SCENARIOS
from formats.outputs import check_output
from labeling.build.config import BuildConfig
from labeling.build.outcome import BuildOutcome
from labeling.build.pipeline import build_dataset
from labeling.export.pulp_dronet import export_pulp_dronet
from labeling.recordings.load import load_acquisition
from labeling.summary import print_build_summary
from schemas.wire import NOMINAL_FPS

MARKER = ".dronet-collect-demo"  # marks a directory the demo may replace
# A spread over the metadata axes: indoor/outdoor, straight/turns/mixed, no/objects/pedestrians,
# overpassing/stand-still, dark/normal/bright/mixed light, 0.5/1.0/1.5 m.
DEMO_SCENARIOS = (
    "u-turn",
    "corridor-dark",
    "office-turns",
    "hallway-pedestrians",
    "outdoor-bright",
    "u-turn-stand",
    "outdoor-dusk",
    "corridor-straight",
    "outdoor-pedestrians",
)
START_TIMEOUT_S = 60.0


class DemoError(RecordingError):
    """A demo step failed (the emulator or the recorder did not do its part)."""


@dataclass(frozen=True, slots=True)
class DemoSettings:
    out: Path
    n_acquisitions: int = 6
    duration_s: float = 30.0  # simulated seconds recorded per acquisition (300 frames)
    time_scale: float = 2.0  # 2x: two flights at a time still leave the recorders CPU
    parallel: int = 2  # flights emulated and recorded at the same time
    seed: int = 0
    workers: int = 2  # build processes
    pilot: str = "scripted"  # "autopilot": the recorder flies each drone (emulate --pilot remote)


@dataclass(frozen=True, slots=True)
class Flight:
    acquisition_id: str
    scenario: str
    seed: int


@dataclass(frozen=True, slots=True)
class FlightResult:
    flight: Flight
    recording: Path
    truth: Path
    wall_s: float
    summary: str  # the recorder's last line


def plan_flights(settings: DemoSettings) -> list[Flight]:
    names = [DEMO_SCENARIOS[i % len(DEMO_SCENARIOS)] for i in range(settings.n_acquisitions)]
    return [Flight(f"demo-{i:02d}-{name}", name, settings.seed + i) for i, name in enumerate(names)]


def _emulate_args(flight: Flight, settings: DemoSettings) -> list[str]:
    # Simulated time runs from process start; the recorder stops first, then SIGINT ends the
    # emulator (which writes the truth). The margin covers connecting at any time scale.
    sim_duration_s = settings.duration_s + 60.0 * settings.time_scale
    remote = ["--pilot", "remote"] if settings.pilot == "autopilot" else []
    return [
        *remote,
        "--scenario",
        flight.scenario,
        "--seed",
        str(flight.seed),
        "--time-scale",
        f"{settings.time_scale:g}",
        "--duration",
        f"{sim_duration_s:g}",
    ]


_STARTUP = threading.Lock()  # one flight connects at a time: starts are the CPU-heavy part
SETTLE_S = 1.0  # after the recording file appears, before the next flight may start
MIN_FRAME_SHARE = 0.5  # fewer frames than this share of duration x fps: fly it again


def _record_args(flight: Flight, settings: DemoSettings) -> list[str]:
    spec = SCENARIOS[flight.scenario]
    chars = spec.characteristics.to_metadata()
    closed_loop = settings.pilot == "autopilot"
    meta = [f"{k}={v}" for k, v in chars.items() if v and k != "date"]
    if closed_loop:  # the collector flies: its autopilot is the pilot of record
        meta = [m for m in meta if not m.startswith("pilot=")] + ["pilot=autopilot"]
    meta += [f"emulator.scenario={flight.scenario}", f"emulator.seed={flight.seed}"]
    meta += [f"emulator.time_scale={settings.time_scale:g}"]
    return [
        *(["--pilot", "autopilot"] if closed_loop else []),
        "--name",
        flight.acquisition_id,
        "--duration",
        f"{settings.duration_s / settings.time_scale:g}",
        *(arg for m in meta for arg in ("--meta", m)),
    ]


def _fly_once(flight: Flight, settings: DemoSettings, root: Path) -> FlightResult:
    sessions, logs = root / "sessions", root / "logs"
    truth = root / "truth" / flight.acquisition_id
    shutil.rmtree(truth, ignore_errors=True)
    started = time.monotonic()
    log_path = logs / f"{flight.acquisition_id}.recorder.log"
    part = sessions / f"{flight.acquisition_id}.mcap.part"
    with _STARTUP:
        try:
            emulator = start_emulator(
                _emulate_args(flight, settings),
                truth,
                logs / f"{flight.acquisition_id}.emulator.log",
                timeout_s=START_TIMEOUT_S,
            )
        except EmulatedFlightError as error:
            raise DemoError(f"flight {flight.acquisition_id!r}: {error}") from None
        recorder = start_recorder(emulator, sessions, _record_args(flight, settings), log_path)
        with contextlib.suppress(EmulatedFlightError):  # the exit code below tells, the log too
            wait_until_recording(recorder, part, START_TIMEOUT_S)
        time.sleep(SETTLE_S)
    try:
        code = recorder.wait(settings.duration_s / settings.time_scale + START_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        code = stop_process(recorder)
    finally:
        emulator_code = emulator.stop()
    if code != 0:
        raise DemoError(
            f"recording {flight.acquisition_id!r} failed (exit {code}); see {str(log_path)!r}"
        )
    if emulator_code != 0:
        raise DemoError(f"the emulator for {flight.acquisition_id!r} exited with {emulator_code}")
    lines = log_path.read_text().replace("\r", "\n").strip().splitlines()
    return FlightResult(
        flight,
        sessions / f"{flight.acquisition_id}.mcap",
        truth,
        time.monotonic() - started,
        lines[-1] if lines else "",
    )


def fly(flight: Flight, settings: DemoSettings, root: Path) -> FlightResult:
    """Emulate and record one acquisition through the real sockets; fly it once more when the
    recording came out short (a link lost on a machine too busy to serve it)."""
    expected = settings.duration_s * NOMINAL_FPS
    log = root / "logs" / f"{flight.acquisition_id}.recorder.log"
    try:
        result = _fly_once(flight, settings, root)
    except DemoError:  # e.g. the recorder gave up on a lost link (exit 3)
        if log.exists():
            log.rename(log.with_suffix(".failed.log"))
        for suffix in (".mcap", ".mcap.part"):
            (root / "sessions" / f"{flight.acquisition_id}{suffix}").unlink(missing_ok=True)
        return _fly_once(flight, settings, root)
    if len(load_acquisition(result.recording).frames) < MIN_FRAME_SHARE * expected:
        log.rename(log.with_suffix(".short.log"))
        result.recording.unlink()
        result = _fly_once(flight, settings, root)
    return result


def collision_agreement(outcome: BuildOutcome, results: Sequence[FlightResult]) -> pd.DataFrame:
    """Per acquisition: frames with a valid range whose collision label equals the truth's
    ``range_true_mm < threshold`` (matched by tick)."""
    import pyarrow.parquet as pq

    threshold = outcome.config.collision.threshold_mm
    data = pq.read_table(
        outcome.out / "data",
        columns=["acquisition_id", "tick", "collision", "range_valid", "copy_index"],
    ).to_pandas()
    data = data[(data["copy_index"] == 0) & data["range_valid"]]
    rows = []
    for result in results:
        truth_path = result.truth / "frames.parquet"
        if not truth_path.exists():
            continue
        truth = pd.read_parquet(truth_path, columns=["tick", "range_true_mm"])
        truth = truth.drop_duplicates("tick")
        ours = data[data["acquisition_id"].astype(str) == result.flight.acquisition_id]
        joined = ours.merge(truth, on="tick", how="inner")
        agree = (joined["collision"] == (joined["range_true_mm"] < threshold).astype(int)).sum()
        rows.append((result.flight.acquisition_id, len(joined), int(agree)))
    return pd.DataFrame(rows, columns=["acquisition_id", "frames", "agree"])


def _is_demo_output(path: Path) -> bool:
    return (
        path.is_dir()
        and not path.is_symlink()
        and ((path / MARKER).is_file() or not any(path.iterdir()))
    )


def _prepare(out: Path) -> Path:
    checked = check_output(
        out, [], option="--out", overwrite=True, kind="a demo output", ours=_is_demo_output
    )
    try:
        if checked.replaces is not None:
            shutil.rmtree(out)
        for sub in ("sessions", "logs", "truth"):
            (out / sub).mkdir(parents=True)
    except OSError as err:
        raise DemoError(f"cannot write the demo output {str(out)!r}: {err}") from err
    (out / MARKER).write_text("made by dronet-collect demo; the demo may replace this folder\n")
    return out


def run_demo(settings: DemoSettings, console: Console | None = None) -> BuildOutcome:
    console = console or Console()
    root = _prepare(settings.out)
    flights = plan_flights(settings)
    started = time.monotonic()
    console.print(
        f"[bold]demo[/]: {len(flights)} emulated flights of {settings.duration_s:g} s at "
        f"{settings.time_scale:g}x, {settings.parallel} at a time -> {root}"
    )
    results: list[FlightResult] = []
    with ThreadPoolExecutor(max_workers=settings.parallel) as pool:
        futures = [pool.submit(fly, f, settings, root) for f in flights]
        for future in futures:
            result = future.result()
            results.append(result)
            console.print(
                f"  recorded {result.flight.acquisition_id} ({result.wall_s:.0f} s): "
                f"{result.summary}"
            )
    recorded_s = time.monotonic() - started
    outcome = build_dataset(
        root / "sessions",
        root / "dataset",
        BuildConfig(seed=settings.seed),
        workers=settings.workers,
    )
    export = export_pulp_dronet(root / "dataset", root / "pulp-dronet")
    print_build_summary(outcome, console)
    _print_flights(console, outcome, results)
    console.print(
        f"recorded in {recorded_s:.0f} s, total {time.monotonic() - started:.0f} s; "
        f"PULP-Dronet layout: {export.n_images} images in {root / 'pulp-dronet'}"
    )
    console.print(
        f"browse it:  dronet-collect browse {root / 'dataset'}\n"
        f"or a flight: dronet-collect browse {root / 'sessions'}   "
        f"(Foxglove opens {root / 'sessions'}/*.mcap too)"
    )
    return outcome


def _print_flights(
    console: Console, outcome: BuildOutcome, results: Sequence[FlightResult]
) -> None:
    scores = collision_agreement(outcome, results)
    agreement = {
        str(a): (int(n), int(k))
        for a, n, k in zip(scores["acquisition_id"], scores["frames"], scores["agree"], strict=True)
    }
    rows = outcome.rows
    table = Table(title="acquisitions")
    for column in (
        "acquisition",
        "scenario",
        "split",
        "frames",
        "collision",
        "yaw = 0",
        "|yaw| > 0.3",
        "labels = truth",
    ):
        table.add_column(
            column, justify="left" if column in ("acquisition", "scenario") else "right"
        )
    for result in results:
        acq = result.flight.acquisition_id
        mine = rows[(rows["acquisition_id"] == acq) & ~rows["augmented"]]
        n = max(len(mine), 1)
        score = "-"
        n_truth, n_agree = agreement.get(acq, (0, 0))
        if n_truth:
            score = f"{n_agree / n_truth:.1%}"
        table.add_row(
            acq,
            result.flight.scenario,
            ",".join(sorted(set(mine["split"]))) or "-",
            str(len(mine)),
            f"{(mine['collision'] == 1).sum() / n:.0%}",
            f"{(mine['yaw_rate'] == 0).sum() / n:.0%}",
            f"{(mine['yaw_rate'].abs() > 0.3).sum() / n:.0%}",
            score,
        )
    console.print(table)
    originals = rows[~rows["augmented"]]
    if len(originals):
        wide = (originals["yaw_rate"].abs() > 0.3).mean()
        console.print(f"yaw-rate labels: {wide:.0%} of the frames have |yaw_rate| > 0.3")
