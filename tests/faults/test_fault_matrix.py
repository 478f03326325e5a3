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
* the collision labels of the dataset follow the rule on the TRUE ToF readings at the frame's
  true exposure (``labels_wrong`` must be 0; see
  :func:`tests.faults.sensor_labels.judge_on_logged_tof`);
  ``labels_agree`` compares with the geometric range at exposure (information only: the ToF
  holds each reading 50 ms and is noisy, so near the threshold or at an edge of the view it
  may differ).

The table is printed; with FAULT_MATRIX_WRITE=1 it also replaces the table of
docs/reliability.md (between markers). Not by default: a test run in someone's work tree must
not leave a modified tracked file behind.
"""

from __future__ import annotations

import json
import os
import subprocess
import threading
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

from labeling.build.config import BuildConfig
from schemas import topics
from schemas.json_time import time_ns
from tests.collector.conftest import (
    DRONET,
    flying,
    inspect_json,
    land,
    start_emulator,
    start_recorder,
    wait_until_recording,
)
from tests.collector.test_record_emulated import image_keys, read_messages
from tests.faults.sensor_labels import judge_on_logged_tof

# Time-scale 1: rendering a frame costs ~12 ms (~25 ms at load 7), so an emulator at scale 2
# takes half a core and, four at a time on a loaded 2-core box, falls behind the wall clock.
TIME_SCALE = 1
# simulated second of the timed faults. The emulators run with --start-on-connect: simulated
# time starts when the recorder connects, so a start-up slowed by a loaded box (up to 20 s
# seen with four flights at once: Python imports starved of CPU) cannot put them before it.
# (Before, it ran from the emulator's start: faults at 14 s, recorders up at 3-8 s, 6-11 s
# into the recording; now 10 s into it, and a flight is up time + 18 s.)
AT = 10
FLIGHT_S = AT + 8  # simulated seconds flown at least (and >= RECORD_S of recording)
RECORD_S = 8  # wall seconds recorded at least
PARALLEL = 4
STARTING = threading.Lock()  # flights start one after the other (then fly side by side)
POSE_TOLERANCE_M = 0.25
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
    f"tcp_close at {AT} s": [f"tcp_close_s={AT}"],
    f"camera_stall 1.5 s at {AT} s": [f"camera_stall_s={AT}"],
    "phantom SOI (tick 0xD8F0+)": [f"tick_start={0xD8FF - AT * 67}"],
    "nina_order B": ["nina_order=B"],
    "radio loss/dup/reorder": ["radio_loss=0.05", "radio_dup=0.02", "radio_reorder=0.05"],
    "stm32 reboot early (4 s)": ["stm32_reboot_s=4"],
    f"stm32 reboot at {AT} s": [f"stm32_reboot_s={AT}"],
    f"stm32 reboot near the end ({FLIGHT_S - 4} s)": [f"stm32_reboot_s={FLIGHT_S - 4}"],
    "two stm32 reboots (5 s, 11 s)": ["stm32_reboot_s=5", "stm32_reboot_again_s=11"],
    "stm32 reboot drops link": [f"stm32_reboot_s={AT}", "stm32_reboot_drops_link=1"],
    "24-bit log tick wrap": [f"tick_start={(1 << 24) - AT * 67}"],
    f"lost edge pair at {AT} s": [f"stm32_lost_ticks_s={AT}"],
    "drift 300 ppm + jitter": ["drift_ppm=300", "rearm_jitter_us=400"],
    "SOI straddles TCP reads 30%": ["soi_straddle=0.3"],
    "truncated JPEG 5% (encoder overflow)": ["jpeg_truncate=0.05"],
    "lost FF D9 footer 10%": ["no_eoi=0.1"],
    f"tcp RST at {AT} s": [f"tcp_rst_s={AT}"],
    f"connected but silent 5 s at {AT - 2} s": [f"tcp_silent_s={AT - 2}", "tcp_silent_ms=5000"],
    "reconnects refused 3 s": [f"tcp_close_s={AT - 2}", "tcp_refuse_ms=3000"],
    "reconnect hangs": [f"tcp_close_s={AT - 2}", "tcp_hang_connects=1"],
    f"GAP8 boot delay {AT - 4} s": [f"gap8_boot_ms={AT * 1000 - 4000}"],
    f"NINA restart: bad header at {AT} s": [f"nina_restart_s={AT}"],
    "missed sync pulse": ["sync_missed=1"],
    f"GAP8-only reset at {AT} s": [f"gap8_reset_s={AT}"],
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
    f"tcp RST at {AT} s": lambda i, logs, a, st: [
        ("rst injected", i.get("tcp_rst", 0), 1),
        ("reset logged", _lines(logs, "disconnect: camera", "reset"), 1),
    ],
    f"connected but silent 5 s at {AT - 2} s": lambda i, logs, a, st: [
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
    f"NINA restart: bad header at {AT} s": lambda i, logs, a, st: [
        ("frames with a bad header", i.get("frames_bad_header", 0), 10),
        ("no-header logged", _lines(logs, "anomaly: ", "without a JPEG header"), 1),
    ],
    "missed sync pulse": lambda i, logs, a, st: [
        ("zero ticks logged", _lines(logs, "sync: every STM32 log tick"), 1),
        ("inspect sync", a.get("collector log: sync", 0), 1),
    ],
    f"GAP8-only reset at {AT} s": lambda i, logs, a, st: [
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
    """One flight; flown again (once) when the recorder came up after the timed faults."""
    timed = [float(f.split("=")[1]) for f in FAULTS[name] if "_s=" in f]
    first_s = min(timed, default=AT)
    flight, up_sim_s, behind = _fly_once(root / "try1", index, name)
    if timed and up_sim_s >= first_s - 2:
        print(f"\n{name}: the recorder was up only at {up_sim_s:.1f} s (simulated); again")
        flight, up_sim_s, behind = _fly_once(root / "try2", index, name)
    elif behind and _matched_share(flight.path) < 0.3:
        # the emulator says it fell behind its schedule (frames left late, in bursts): the
        # sync rightly refuses most matches; that is the box, not the product
        print(f"\n{name}: the emulator fell behind ({behind.strip()}); again")
        flight, up_sim_s, behind = _fly_once(root / "try2", index, name)
    elif refused := _refused_under_jitter(flight.path):
        # a counter offset is refused when the host times cannot place it within half a tick
        # (log-sample jitter of tens of ms: an overloaded box); the file says so itself
        print(f"\n{name}: {refused}; again")
        flight, up_sim_s, behind = _fly_once(root / "try2", index, name)
    # a timed fault must happen while recording (else its row proves nothing)
    assert not timed or up_sim_s < first_s - 2, (name, up_sim_s)
    return flight


def _refused_under_jitter(path: Path) -> str:
    """Why a refused counter offset is the box's doing ("" when none was, or not so): the
    recording's median log-sample jitter is 10 ms or more."""
    sync = _metadata(path).get("sync", {})
    refused = [v for k, v in sync.items() if k.startswith("counter_offset_") and "refused" in v]
    jitter_ns = float(sync.get("sample_jitter_ns", "nan"))
    if refused and jitter_ns >= 10e6:
        return f"offset {refused[0]} at {jitter_ns / 1e6:.0f} ms of sample jitter"
    return ""


def _matched_share(path: Path) -> float:
    messages = read_messages(path)
    matched = sum(bool(json.loads(d)["matched"]) for _t, d in messages.get(topics.SYNC_MATCH, []))
    return matched / max(1, len(messages.get(topics.CAMERA_IMAGE, [])))


def _fly_once(root: Path, index: int, name: str) -> tuple[Flight, float, str]:
    """Emulate (no --duration: it runs until SIGINT) and record; end the flight once it has
    lasted FLIGHT_S simulated seconds and the recorder has been up RECORD_S wall seconds.
    Also returns the latest simulated second at which the recorder can have come up, and the
    emulator's "fell behind" line ("" when it kept its schedule)."""
    acquisition = f"f{index:02d}"
    tmp = root / acquisition
    switches = [a for f in FAULTS[name] for a in ("--fault", f)]
    STARTING.acquire()  # one start-up at a time: eight processes importing at once on 2 cores
    starting = True
    try:
        launched_s = time.monotonic()  # <= the emulator's process start: sim time bound
        emulator = start_emulator(
            tmp,
            "--time-scale",
            str(TIME_SCALE),
            "--seed",
            str(20 + index),
            "--start-on-connect",
            *switches,
        )
        ready_s = time.monotonic()
        spawned_ns = time.time_ns()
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
        with flying(emulator, recorder):
            wait_until_recording(recorder, root / "sessions" / f"{acquisition}.mcap.part", 90)
            up_s = time.monotonic()
            time.sleep(max(0.0, up_s + _quiet_start_s(name) - time.monotonic()))
            STARTING.release()
            starting = False
            # simulated time began at the recorder's first datagram, before up_s
            end_s = up_s + max(FLIGHT_S / TIME_SCALE, RECORD_S)
            time.sleep(max(0.0, end_s - time.monotonic()))
            _out, err = land(emulator, recorder)
    finally:
        if starting:
            STARTING.release()
    assert recorder.returncode == 0, (name, err)
    path = root / "sessions" / f"{acquisition}.mcap"
    print(f"\n{name}: {_startup(path, ready_s - launched_s, spawned_ns, up_s - launched_s)}")
    up_sim_s = _first_sent_s(emulator.truth)
    behind = [ln for ln in emulator.log_tail().splitlines() if "fell up to" in ln]
    return Flight(name, acquisition, path, emulator.truth), up_sim_s, "".join(behind[-1:])


def _one_sided_reboot(name: str) -> bool:
    """A row whose flight after an STM32 reboot that keeps the link must be matched.

    Its counter offset is placed on host times; with four flights sharing two cores the log
    samples' host jitter reaches 20-40 ms and the offset is rightly refused, so these rows fly
    alone, after the others.
    """
    faults = FAULTS[name]
    return any(f.startswith("stm32_reboot_s=") for f in faults) and not any(
        f.startswith("stm32_reboot_drops_link=") for f in faults
    )


def _quiet_start_s(name: str) -> float:
    """Wall seconds the next flight's start-up waits after this one's recorder is up.

    An STM32 reboot's counter offset is decided on the host times of the frames on both sides
    of it: all of epoch 0's frames (only 20-40 before a reboot at 4-5 s) and the 64 after the
    new sync pulse (6.4 s). The next flight's start-up (two Python processes importing on a
    2-core box, 3-8 s) would land on exactly that window and only for these rows, and with so
    few reference frames a few ms of extra host jitter push the estimate's 3 standard errors
    past half a tick: the offset is then rightly refused and nothing after the reboot matched.
    So before AT the window is kept free of start-ups; the other rows share the matrix's load.
    """
    reboots = [float(f.split("=")[1]) for f in FAULTS[name] if f.startswith("stm32_reboot_s=")]
    early = [s for s in reboots if s < AT]
    return (min(early) + 0.6 + 6.4 + 1.0) / TIME_SCALE if early else 0.0


def _first_sent_s(truth: Path) -> float:
    """The simulated second by which the recorder had both links: its first frame and its
    first log sample (the truth holds only what reached a connected client)."""
    frames = pd.read_parquet(truth / "frames.parquet", columns=["latch_ns"])
    samples = pd.read_parquet(truth / "samples.parquet", columns=["true_ns"])
    if frames.empty or samples.empty:
        return float("inf")
    return max(float(frames["latch_ns"].min()), float(samples["true_ns"].min())) / 1e9


def _startup(path: Path, emulator_s: float, spawned_ns: int, up_s: float) -> str:
    """Where a flight's start-up went: the emulator's own start, the recorder's start until its
    cflib link was up (the ``connect: radio`` line says how long the connect itself took), the
    camera."""
    with path.open("rb") as stream:
        logs = [
            (m.log_time, Log.FromString(m.data).message)
            for _, _, m in make_reader(stream).iter_messages(topics=[topics.COLLECTOR_LOG])
        ]
    radio = next(((t, m) for t, m in logs if m.startswith("connect: radio")), None)
    camera = next((t for t, m in logs if m.startswith("connect: camera")), None)
    if radio is None or camera is None:
        return f"recorder up at {up_s:.1f} s (no connect lines)"
    took = radio[1].rpartition("(connected in ")[2].rstrip(")")
    return (
        f"emulator ready {emulator_s:.1f} s; recorder radio connected "
        f"{(radio[0] - spawned_ns) / 1e9:.1f} s after its start ({took}), camera "
        f"{(camera - spawned_ns) / 1e9:.1f} s; up at {up_s:.1f} s wall"
    )


def _inspect(path: Path) -> tuple[dict[str, int], dict[str, int]]:
    """inspect's anomalies, and what it counts as the end of a link's stream (the frame in
    flight when the emulator stopped, the link-loss lines after)."""
    found = inspect_json(path)
    return found.get("anomalies", {}), found.get("stream_end", {})


def _row(flight: Flight, dataset: pd.DataFrame, threshold_mm: int) -> dict[str, object]:
    messages = defaultdict(list, read_messages(flight.path))  # a topic may have no message
    truth = pd.read_parquet(flight.truth / "frames.parquet")
    truth_crcs = Counter(truth["jpeg_crc32"].astype(np.int64).tolist())
    images = image_keys(messages)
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
    after, after_matched, off_time = _after_reboots(flight, messages, images)
    labelled_all = ours.merge(truth.drop_duplicates("tick"), on="tick")
    labelled = labelled_all[labelled_all["range_valid"]]
    # against the geometry (information: the ToF holds each reading 50 ms, so at an edge of
    # the view the sensor lags the true range: see reliability.md)
    disagree = labelled["collision"] != (labelled["range_true_mm"] < threshold_mm).astype(int)
    agree = int((~disagree).sum())
    samples = pd.read_parquet(flight.truth / "samples.parquet")
    judgement = judge_on_logged_tof(labelled_all, samples, BuildConfig().collision)
    labels_wrong, ambiguous = judgement.wrong, judgement.ambiguous
    injected: dict[str, int] = json.loads((flight.truth / "faults.json").read_text())
    anomalies, stream_end = _inspect(flight.path)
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
            n
            for kind, n in (*anomalies.items(), *stream_end.items())
            if kind.startswith("camera frame: ")
        ),
        "foreign_images": foreign,
        "matched": matched,
        "matched_wrongly": wrong,
        "after_reboot": f"{after_matched}/{after}" if after else "-",
        "wrong_time": off_time,
        "labels_agree": f"{agree}/{len(labelled)}",
        "labels_wrong": labels_wrong,
        "labels_ambiguous": ambiguous,
        "samples": int(stats["radio_samples"]),
        "link_losses": f"{stats['radio_losses']}/{stats['camera_losses']}",
        "injected": " ".join(f"{k}={v}" for k, v in injected.items()) or "-",
        "counted": " ".join(f"{what}={got}" for what, got, _ in checks) or "-",
        "_checks": checks,
    }


def _after_reboots(
    flight: Flight, messages: dict[str, list[tuple[int, bytes]]], images: Counter[int]
) -> tuple[int, int, int]:
    """(intact frames exposed after an STM32 reboot's new sync pulse, of which matched, matched
    frames whose state sample is not where the match says). Truth: the STM32 boots of
    samples.parquet; the matched sample is the truth's of that tick nearest the exposure, which
    must lie within the gap (30 ms) plus a tick: a counter offset one tick off moves every
    post-reboot match 15 ms, so the median of those distances must also stay under 7.5 ms."""
    truth = pd.read_parquet(flight.truth / "frames.parquet").drop_duplicates("tick")
    samples = pd.read_parquet(flight.truth / "samples.parquet")
    samples = samples[samples["range.front"].notna() & (samples["tick"] > 0)]
    synced = samples[samples["epoch"] > 0].groupby("epoch")["true_ns"].min()
    if synced.empty:
        return 0, 0, 0
    intact = truth[truth["jpeg_crc32"].astype(np.int64).isin(list(images))]
    post = intact[intact["exposure_ns"] >= synced.min() + 30_000_000]
    matches = [json.loads(d) for _t, d in messages[topics.SYNC_MATCH]]
    by_tick = {m["frame_tick"]: m for m in matches if m["matched"]}
    matched = [by_tick[t] for t in post["tick"] if t in by_tick]
    exposure = post.set_index("tick")["exposure_ns"]
    ticks = samples.groupby("tick")["true_ns"].apply(np.asarray).to_dict()
    distances = []
    wrong = 0
    for m in matched:
        when = ticks.get(m["state_tick"], np.array([np.inf]))
        d = float(np.min(np.abs(when - exposure.loc[m["frame_tick"]])))
        distances.append(d)
        wrong += d > 45_000_000
    if distances and float(np.median(distances)) > 7_500_000:
        wrong = max(wrong, 1)
    return len(post), len(matched), wrong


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
@pytest.mark.timeout(1200)  # ~7 min quiet (27 flights, start-ups serialised, reboots alone)
def test_fault_matrix(tmp_path: Path) -> None:
    selected = _selected()
    alone = [item for item in selected if _one_sided_reboot(item[1])]
    with ThreadPoolExecutor(PARALLEL) as pool:
        shared = [item for item in selected if item not in alone]
        results = pool.map(lambda item: _fly(tmp_path, *item), shared, timeout=900)
        flown = dict(zip(shared, results, strict=True))
    # one at a time, with nothing else flying: their counter offsets are judged (>= 95 % matched)
    flown |= {item: _fly(tmp_path, *item) for item in alone}
    flights = [flown[item] for item in selected]
    sessions = tmp_path / "sessions"  # the flights' files (of their last try), for one build
    sessions.mkdir()
    for flight in flights:
        (sessions / flight.path.name).symlink_to(flight.path)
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
    data["crc"] = [zlib.crc32(value["bytes"]) for value in data["image"]]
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
        assert row["matched_wrongly"] == 0 and row["wrong_time"] == 0, row
        assert row["labels_wrong"] == 0, row
        # the flight after a one-sided STM32 reboot is matched; after a reboot that drops the
        # link, or a GAP8 reset, the counter offset may be ambiguous, and then it is refused
        # (no match at all after it, which matched_wrongly above already holds to)
        if row["after_reboot"] != "-" and _one_sided_reboot(str(row["fault"])):
            got, post = map(int, str(row["after_reboot"]).split("/"))
            assert post >= 10 and got >= 0.95 * post, row
        # most intact frames get matched (a matcher that gives up would pass everything else)
        recorded = int(str(row["recorded"]))
        assert recorded < 30 or int(str(row["matched"])) >= 0.3 * recorded, row
        assert int(str(row["recorded"])) >= 0.5 * int(str(row["sent"])), row
        for what, got, least in row["_checks"]:  # type: ignore[attr-defined]
            assert got >= least, (row["fault"], what, got, least)


# ---------------------------------------------------------------------------- pilot rows
# The pilot path against `emulate --pilot remote`, judged on the emulator's truth: the gamepad
# unplugged mid-flight (hover, then land, logged), and the recorder killed mid-flight (kill -9:
# no stop sequence goes out, so the drone's own commander watchdog must bring it down).
PILOT_EMULATOR = ("--pilot", "remote", "--scenario", "corridor-straight", "--duration", "600")
WATCHDOG_LEVEL_S = 0.5  # COMMANDER_WDT_TIMEOUT_STABILIZE
WATCHDOG_OFF_S = 2.0  # COMMANDER_WDT_TIMEOUT_SHUTDOWN
SUPERVISOR_PERIOD_S = 0.04  # the watchdog is judged at 25 Hz
FLY_BEFORE_KILL_S = 7.0  # the autopilot arms 1 s after the first pose, then climbs 2 s


def _gamepad_gone(root: Path) -> dict[str, object]:
    """Arm, take off, yaw; unplug the pad mid-flight: the drone must hover, then land."""
    from tests.collector.pilot.test_remote_flight import Flight as PadFlight
    from tests.collector.pilot.test_remote_flight import logs as log_texts

    emulator = start_emulator(root, *PILOT_EMULATOR)
    try:
        flight = PadFlight(emulator, root / "sessions")
        flight.take_off()
        flight.pad.set_axis("leftx", 0.5)
        time.sleep(1.0)
        flight.pad.detach()
        time.sleep(6.0)  # 1 s of hover, then 1 m at 0.3 m/s, then the stop sequence
        path = flight.end()
        assert emulator.stop() == 0, emulator.log_tail()
    finally:
        emulator.stop()
    trajectory = pd.read_parquet(emulator.truth / "trajectory.parquet")
    events = pd.read_parquet(emulator.truth / "events.parquet")
    sent = [json.loads(d) for _t, d in read_messages(path)[topics.PILOT_SETPOINT]]
    lost = next(s for s in sent if not s["stick"]["connected"])  # the first period without it
    landing = [s for s in sent if s["phase"] == "landing"]
    held = [s for s in landing if s["z_m"] == landing[0]["z_m"]]
    hover_s = (time_ns(held[-1]["host_send_time"]) - time_ns(lost["host_send_time"])) / 1e9
    last = trajectory.iloc[-1]
    return {
        "fault": "gamepad gone mid-flight",
        "logged": sum("gamepad lost while flying" in t for t in log_texts(path)),
        "hover_s": round(hover_s, 2),
        "flown_on": int(any(s["phase"] == "flying" for s in sent[sent.index(lost) :])),
        "yaw_after_dps": max(abs(float(s["yaw_rate_dps"])) for s in landing),
        "down_and_off": bool(last["z_m"] < 0.05 and not last["motors_on"]),
        "crashes": int((events["kind"] == "crash").sum()),
        "level_out_s": "-",
        "motors_off_s": "-",
    }


def _recorder_killed(root: Path) -> dict[str, object]:
    """``record --pilot autopilot`` flying, then kill -9: the watchdog levels, then stops it."""
    emulator = start_emulator(root, *PILOT_EMULATOR, "--start-on-connect")
    recorder = start_recorder(
        emulator, root / "sessions", "--name", "killed", "--pilot", "autopilot",
        "--meta", "emulator.time_scale=1",
    )  # fmt: skip
    with flying(emulator, recorder):
        wait_until_recording(recorder, root / "sessions" / "killed.mcap.part", 90)
        time.sleep(FLY_BEFORE_KILL_S)
        recorder.kill()
        recorder.wait(10)
        time.sleep(WATCHDOG_OFF_S + 1.0)
        assert emulator.stop() == 0, emulator.log_tail()
    setpoints = pd.read_parquet(emulator.truth / "setpoints.parquet")
    trajectory = pd.read_parquet(emulator.truth / "trajectory.parquet")
    events = pd.read_parquet(emulator.truth / "events.parquet")
    last_ns = int(setpoints[setpoints["port"].isin([3, 7])]["t_ns"].max())
    after = events[events["t_ns"] > last_ns]
    state = after[after["kind"] == "state"]
    level = state[state["detail"].str.endswith("warning_level_out")]["t_ns"]
    off = after[(after["kind"] == "motors") & (after["detail"] == "off")]["t_ns"]
    was = trajectory[trajectory["t_ns"] <= last_ns].iloc[-1]
    last = trajectory.iloc[-1]
    return {
        "fault": "recorder killed mid-flight",
        "logged": "-",
        "hover_s": "-",
        "flown_on": "-",
        "yaw_after_dps": "-",
        "flying_when_killed": bool(was["state"] == "flying" and was["z_m"] > 0.2),
        "down_and_off": bool(last["z_m"] < 0.05 and not last["motors_on"]),
        "crashes": int((events["kind"] == "crash").sum()),
        "level_out_s": round((int(level.iloc[0]) - last_ns) / 1e9, 3) if len(level) else "never",
        "motors_off_s": round((int(off.iloc[0]) - last_ns) / 1e9, 3) if len(off) else "never",
    }


@pytest.mark.slow
def test_pilot_fault_rows(tmp_path: Path) -> None:
    gone = _gamepad_gone(tmp_path / "gamepad")
    killed = _recorder_killed(tmp_path / "killed")
    rows = [{k: r.get(k, "-") for k in (*gone, "flying_when_killed")} for r in (gone, killed)]
    print("\n" + _markdown(rows))
    # gone: logged, hovered hover_before_land_s (one control period either way), landed
    assert gone["logged"] == 1 and gone["flown_on"] == 0 and gone["yaw_after_dps"] == 0, gone
    assert float(str(gone["hover_s"])) == pytest.approx(1.0, abs=0.03), gone
    assert gone["down_and_off"] and gone["crashes"] == 0, gone
    # killed: the firmware's watchdog, at the supervisor's 25 Hz: level at 0.5 s, off at 2 s
    assert killed["flying_when_killed"], killed
    level_s, off_s = float(str(killed["level_out_s"])), float(str(killed["motors_off_s"]))
    assert WATCHDOG_LEVEL_S <= level_s <= WATCHDOG_LEVEL_S + SUPERVISOR_PERIOD_S, killed
    assert WATCHDOG_OFF_S <= off_s <= WATCHDOG_OFF_S + SUPERVISOR_PERIOD_S, killed
    assert killed["down_and_off"], killed
