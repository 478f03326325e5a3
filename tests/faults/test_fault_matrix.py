"""The fault matrix: for each fault, emulate + record + build, then compare with ``--truth``.

Per fault one emulated flight (time-scale 2, a few at a time on ephemeral ports), recorded with
the online matcher (``/sync/match``), then ONE ``build`` over all recordings. Then, against the
emulator's truth:

* every frame whose image reached the recorder intact is in the MCAP and in the dataset
  (an image is intact when its CRC is one the GAP8 encoded);
* every damaged frame (``/camera/frame`` status != ok) is logged on ``/collector/log``
  (``anomaly: frame N <status>``) and counted by ``inspect``;
* no frame is matched wrongly: a matched frame's pose (``/sync/match``) lies within
  POSE_TOLERANCE_M of the true pose at its true exposure (a match across a gap or an epoch
  would be off by hundreds of ms of flight);
* the collision labels of the dataset follow the rule on the TRUE range (``range_true_mm <
  threshold``): ``labels_wrong`` counts the frames labelled the other way whose true range is
  more than LABEL_BAND_MM from the threshold; at most 1 (or 2 %) per flight (0-1 are seen:
  open point in docs/reliability.md; the ToF noise flips frames right at the threshold).

The table is printed; with FAULT_MATRIX_WRITE=1 it also replaces the table of
docs/reliability.md (between markers). Not by default: a test run in someone's work tree must
not leave a modified tracked file behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import zlib
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader

from labeling.config import BuildConfig
from schemas import topics
from tests.collector.conftest import DRONET, start_emulator, start_recorder
from tests.collector.test_record_emulated import _image_keys, _messages

TIME_SCALE = 2
FLIGHT_S = 24  # simulated; the recorder is up after ~3-8 s (wall) on a loaded box
PARALLEL = 3
POSE_TOLERANCE_M = 0.25
LABEL_BAND_MM = 200  # true ranges this close to the threshold may be labelled either way
REPORT = Path(__file__).resolve().parents[2] / "docs" / "reliability.md"
# every labelled frame in the dataset once: no balancing, no augmented copies
BUILD_TOML = "[balance]\nremove_fraction = 0.0\n[augment]\nenabled = false\n"
BEGIN, END = "<!-- fault-matrix:begin -->", "<!-- fault-matrix:end -->"

# fault name -> emulator --fault switches (simulated seconds: after the recorder is up)
FAULTS: dict[str, list[str]] = {
    "none": [],
    "camera_drop 10%": ["camera_drop=0.1"],
    "final_4b 5% (merged frames)": ["final_4b=0.05"],
    "tcp_split 50%": ["tcp_split=0.5"],
    "tcp_close at 16 s": ["tcp_close_s=16"],
    "camera_stall 1.5 s at 16 s": ["camera_stall_s=16"],
    "phantom SOI (tick 0xD8F0+)": [f"tick_start={0xD8FF - 16 * 67}"],
    "nina_order B": ["nina_order=B"],
    "radio loss/dup/reorder": ["radio_loss=0.05", "radio_dup=0.02", "radio_reorder=0.05"],
    "stm32 reboot at 16 s": ["stm32_reboot_s=16"],
    "stm32 reboot drops link": ["stm32_reboot_s=16", "stm32_reboot_drops_link=1"],
    "24-bit log tick wrap": [f"tick_start={(1 << 24) - 16 * 67}"],
    "lost edge pair at 16 s": ["stm32_lost_ticks_s=16"],
    "drift 300 ppm + jitter": ["drift_ppm=300", "rearm_jitter_us=400"],
    "SOI straddles TCP reads 30%": ["soi_straddle=0.3"],
    "truncated JPEG 5% (encoder overflow)": ["jpeg_truncate=0.05"],
    "lost FF D9 footer 10%": ["no_eoi=0.1"],
    "tcp RST at 16 s": ["tcp_rst_s=16"],
    "connected but silent 5 s at 14 s": ["tcp_silent_s=14", "tcp_silent_ms=5000"],
    "reconnects refused 3 s": ["tcp_close_s=14", "tcp_refuse_ms=3000"],
    "reconnect hangs": ["tcp_close_s=14", "tcp_hang_connects=1"],
    "GAP8 boot delay 12 s": ["gap8_boot_ms=12000"],
    "NINA restart: bad header at 16 s": ["nina_restart_s=16"],
    "missed sync pulse": ["sync_missed=1"],
    "GAP8-only reset at 16 s": ["gap8_reset_s=16"],
    "slow Wi-Fi: latch lag": ["wifi_kbps=900", "wifi_sigma=0.4"],
    "short log packets 2%": ["radio_short=0.02"],
}


def _lines(logs: list[str], prefix: str, contains: str = "") -> int:
    return sum(m.startswith(prefix) and contains in m for m in logs)


# fault -> what the recording must show: (what, observed, expected minimum) from
# (injected = the emulator's faults.json, logs = /collector/log lines, inspect anomalies, stats)
Check = tuple[str, int, int]
EXPECT: dict[str, object] = {
    "SOI straddles TCP reads 30%": lambda i, logs, a, st: [
        ("straddles injected", i.get("soi_straddles", 0), 1)
    ],
    "truncated JPEG 5% (encoder overflow)": lambda i, logs, a, st: [
        ("truncated injected", i.get("frames_jpeg_truncate", 0), 1),
        ("truncated counted", a.get("camera frame: truncated", 0), i["frames_jpeg_truncate"]),
    ],
    "lost FF D9 footer 10%": lambda i, logs, a, st: [
        ("footer lines", _lines(logs, "footer: "), i["frames_without_footer"]),
        ("inspect footer", a.get("collector log: footer", 0), i["frames_without_footer"]),
        ("decoder no_footer", int(st["no_footer"]), i["frames_without_footer"]),
    ],
    "tcp RST at 16 s": lambda i, logs, a, st: [
        ("rst injected", i.get("tcp_rst", 0), 1),
        ("reset logged", _lines(logs, "disconnect: camera", "reset"), 1),
    ],
    "connected but silent 5 s at 14 s": lambda i, logs, a, st: [
        ("silent frames", i.get("tcp_silent_frames", 0), 10),
        ("stall logged", _lines(logs, "disconnect: camera", "no byte"), 1),
    ],
    "reconnects refused 3 s": lambda i, logs, a, st: [
        ("refusals logged", _lines(logs, "reconnect: camera", "refused"), 1),
    ],
    "reconnect hangs": lambda i, logs, a, st: [
        ("hung connects", i.get("tcp_hung_connects", 0), 1),
        ("stall logged", _lines(logs, "disconnect: camera", "no byte"), 1),
    ],
    "NINA restart: bad header at 16 s": lambda i, logs, a, st: [
        ("frames with a bad header", i.get("frames_bad_header", 0), 10),
        ("no-header logged", _lines(logs, "anomaly: ", "without a JPEG header"), 1),
    ],
    "missed sync pulse": lambda i, logs, a, st: [
        ("zero ticks logged", _lines(logs, "sync: every STM32 log tick"), 1),
        ("inspect sync", a.get("collector log: sync", 0), 1),
    ],
    "GAP8-only reset at 16 s": lambda i, logs, a, st: [
        ("reset injected", i.get("frames_gap8_reset", 0), 1),
        ("stall logged", _lines(logs, "disconnect: camera", "no byte"), 1),
    ],
    "short log packets 2%": lambda i, logs, a, st: [
        ("short injected", i.get("log_packets_short", 0), 10),
        ("bad packets counted", int(st["radio_bad_packets"]), i["log_packets_short"]),
        (
            "bad packets logged",
            _lines(logs, "anomaly: log packet"),
            min(50, i["log_packets_short"]),
        ),
    ],
}


@dataclass
class Flight:
    name: str
    acquisition: str
    path: Path
    truth: Path


def _fly(root: Path, index: int, name: str) -> Flight:
    acquisition = f"f{index:02d}"
    tmp = root / acquisition
    switches = [a for f in FAULTS[name] for a in ("--fault", f)]
    emulator = start_emulator(
        tmp,
        "--duration",
        str(FLIGHT_S),
        "--time-scale",
        str(TIME_SCALE),
        "--seed",
        str(20 + index),
        *switches,
    )
    recorder = start_recorder(
        emulator,
        root / "sessions",
        "--name",
        acquisition,
        "--meta",
        f"emulator.time_scale={TIME_SCALE}",
        "--meta",
        f"emulator.seed={20 + index}",
    )
    try:
        emulator.proc.wait(FLIGHT_S / TIME_SCALE + 60)
        assert emulator.stop() == 0, emulator.log_tail()
        time.sleep(0.5)
        recorder.send_signal(signal.SIGINT)
        _out, err = recorder.communicate(timeout=60)
    finally:
        for proc in (recorder, emulator.proc):
            if proc.poll() is None:
                proc.kill()
                proc.wait(30)
    assert recorder.returncode == 0, (name, err)
    return Flight(name, acquisition, root / "sessions" / f"{acquisition}.mcap", emulator.truth)


def _inspect(path: Path) -> dict[str, int]:
    proc = subprocess.run(
        [DRONET, "inspect", str(path), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    anomalies: dict[str, int] = json.loads(proc.stdout).get("anomalies", {})
    return anomalies


def _row(flight: Flight, dataset: pd.DataFrame, threshold_mm: int) -> dict[str, object]:
    messages = defaultdict(list, _messages(flight.path))  # a topic may have no message
    truth = pd.read_parquet(flight.truth / "frames.parquet")
    truth_crcs = Counter(truth["jpeg_crc32"].astype(np.int64).tolist())
    images = _image_keys(messages)
    camera = [json.loads(d) for _t, d in messages[topics.CAMERA_FRAME]]
    damaged = [f for f in camera if f["status"] != "ok"]
    logs = [Log.FromString(d).message for _t, d in messages[topics.COLLECTOR_LOG]]
    logged = sum(m.startswith("anomaly: frame ") for m in logs)
    # intact = an image the GAP8 encoded; every intact AND matched one must be in the dataset
    # (no balancing, no augmentation: see BUILD_TOML); unmatched frames have no label
    intact = truth_crcs & images
    matched_ticks = {
        m["frame_tick"]
        for m in (json.loads(d) for _t, d in messages[topics.SYNC_MATCH])
        if m["matched"]
    }
    labellable = truth[truth["tick"].isin(matched_ticks)]
    wanted = Counter(labellable["jpeg_crc32"].astype(np.int64).tolist()) & intact
    ours = dataset[dataset["acquisition_id"] == flight.acquisition]
    in_dataset = Counter(ours["crc"].tolist()) & truth_crcs
    missing_from_dataset = sum((wanted - in_dataset).values())
    foreign = sum((images - truth_crcs).values())  # an image the GAP8 never encoded
    # wrong matches: the matched pose against the true pose at the true exposure
    by_tick = truth.drop_duplicates("tick").set_index("tick")
    wrong = matched = 0
    for _t, data in messages[topics.SYNC_MATCH]:
        match = json.loads(data)
        if not match["matched"] or match["x_m"] is None or match["frame_tick"] not in by_tick.index:
            continue
        matched += 1
        true = by_tick.loc[match["frame_tick"]]
        error = float(np.hypot(match["x_m"] - true["x_m"], match["y_m"] - true["y_m"]))
        wrong += error > POSE_TOLERANCE_M
    labelled = ours.merge(truth.drop_duplicates("tick"), on="tick")
    labelled = labelled[labelled["range_valid"]]
    disagree = labelled["collision"] != (labelled["range_true_mm"] < threshold_mm).astype(int)
    agree = int((~disagree).sum())
    # the ToF reading is noisy: only a frame clearly on one side of the threshold is wrong
    far = (labelled["range_true_mm"] - threshold_mm).abs() > LABEL_BAND_MM
    labels_wrong = int((disagree & far).sum())
    injected: dict[str, int] = json.loads((flight.truth / "faults.json").read_text())
    anomalies = _inspect(flight.path)
    stats = _metadata(flight.path)["recording_stats"]
    expect = EXPECT.get(flight.name)
    checks: list[Check] = expect(injected, logs, anomalies, stats) if callable(expect) else []
    return {
        "fault": flight.name,
        "sent": len(truth),
        "recorded": sum(intact.values()),
        "in_dataset": sum(in_dataset.values()),
        "missing_from_dataset": missing_from_dataset,
        "damaged": len(damaged),
        "damaged_logged": logged,
        "damaged_inspect": sum(
            n for kind, n in anomalies.items() if kind.startswith("camera frame: ")
        ),
        "foreign_images": foreign,
        "matched": matched,
        "matched_wrongly": wrong,
        "labels_agree": f"{agree}/{len(labelled)}",
        "labels_wrong": labels_wrong,
        "injected": " ".join(f"{k}={v}" for k, v in injected.items()) or "-",
        "counted": " ".join(f"{what}={got}" for what, got, _ in checks) or "-",
        "_checks": checks,
    }


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def _markdown(rows: list[dict[str, object]]) -> str:
    keys = [k for k in rows[0] if not k.startswith("_")]
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def _write_report(table: str) -> None:
    text = REPORT.read_text() if REPORT.exists() else f"{BEGIN}\n{END}\n"
    if BEGIN not in text:
        text += f"\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    _old, tail = rest.split(END, 1)
    stamp = f"Last run: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {FLIGHT_S} s "
    stamp += f"simulated per fault at time-scale {TIME_SCALE}."
    REPORT.write_text(f"{head}{BEGIN}\n{stamp}\n\n{table}\n{END}{tail}")


def _selected() -> list[tuple[int, str]]:
    """All faults; FAULT_MATRIX_ONLY="a|b" keeps those whose name contains a or b (to debug)."""
    wanted = [w for w in os.environ.get("FAULT_MATRIX_ONLY", "").split("|") if w]
    return [(i, n) for i, n in enumerate(FAULTS) if not wanted or any(w in n for w in wanted)]


@pytest.mark.slow
def test_fault_matrix(tmp_path: Path) -> None:
    with ThreadPoolExecutor(PARALLEL) as pool:
        flights = list(pool.map(lambda item: _fly(tmp_path, *item), _selected(), timeout=900))
    dataset_dir = tmp_path / "dataset"
    config = tmp_path / "build.toml"
    config.write_text(BUILD_TOML)
    proc = subprocess.run(
        [
            DRONET,
            "build",
            str(tmp_path / "sessions"),
            "-o",
            str(dataset_dir),
            "--config",
            str(config),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    data = pq.read_table(
        dataset_dir / "data",
        columns=["acquisition_id", "tick", "collision", "range_valid", "copy_index", "image"],
    ).to_pandas()
    data = data[data["copy_index"] == 0].copy()
    data["acquisition_id"] = data["acquisition_id"].astype(str)
    data["crc"] = [zlib.crc32(b) for b in data["image"]]
    threshold = BuildConfig().collision.threshold_mm
    rows = [_row(f, data, threshold) for f in flights]
    table = _markdown(rows)
    print("\n" + table)
    if os.environ.get("FAULT_MATRIX_WRITE") == "1":
        _write_report(table)
    for row in rows:
        assert row["foreign_images"] == 0, row
        assert row["missing_from_dataset"] == 0, row
        assert row["damaged"] == row["damaged_logged"] == row["damaged_inspect"], row
        assert row["matched_wrongly"] == 0, row
        # 0-1 frame per flight is seen clearly on the wrong side (open point in reliability.md)
        total = int(str(row["labels_agree"]).split("/")[1])
        assert int(str(row["labels_wrong"])) <= max(1, 0.02 * total), row
        assert int(str(row["recorded"])) >= 0.5 * int(str(row["sent"])), row
        for what, got, least in row["_checks"]:  # type: ignore[attr-defined]
            assert got >= least, (row["fault"], what, got, least)
