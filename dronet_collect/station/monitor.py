"""Adapter. What the console shows from the live link's events (latest frame, recent ToF / yaw /
battery / link / sync, the path, each matched frame's label); host ns; one writer thread."""

from __future__ import annotations

import itertools
import json
import threading
from collections import OrderedDict, deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from collector import messages
from collector.camera.frame import DecodedFrame, FrameStatus
from collector.live import LinkEvent
from collector.matching import MatchMessage
from collector.radio import RadioSample
from collector.session import LogEvent
from collector.sync.clock import EpochRule, EpochTracker
from labeling.build.config import BuildConfig
from labeling.build.labels import collision_labels, label_frames, yaw_rate_labels
from labeling.recordings.load import frame_table
from schemas.json_time import with_ns_times
from schemas.wire import LOG_BLOCKS, NOMINAL_FPS, TICK_PERIOD_NS, LogBlockSpec

RANGE_VAR, STATUS_VAR, YAW_CMD_VAR = "range.front", "mRange.rangeStatusFront", "ctrltarget.yaw"
VBAT_VAR = "pm.vbat"
POSE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw")
SERIES_LEN = 16384  # samples kept per plot series (> window × the fastest block × 4)
FRAMES_KEPT = 2048  # camera docs kept to label matches (> the matcher's lag at 4x)
PATH_STEP_NS = 100_000_000  # one path point per 100 ms
PATH_POINTS = 6000  # 10 min of path
RATE_WINDOW_NS = 2_000_000_000  # link rates over the last 2 s
LOG_LINES = 8
RECENT_LABELS = 8  # matched frames listed under the image
PLOT_POINTS = 400  # per series on the wire


class Ring:
    """Time-stamped rows in preallocated arrays (oldest overwritten): O(1) append, and the
    rows since a time by one binary search."""

    def __init__(self, size: int, columns: int) -> None:
        self._t = np.zeros(size, dtype=np.int64)
        self._v = np.zeros((size, columns), dtype=np.float64)
        self._n = 0  # rows ever appended

    def __len__(self) -> int:
        return min(self._n, self._t.shape[0])

    def append(self, t_ns: int, *values: float) -> None:
        i = self._n % self._t.shape[0]
        self._t[i] = t_ns
        self._v[i] = values
        self._n += 1

    def last(self) -> tuple[int, NDArray[np.float64]] | None:
        if self._n == 0:
            return None
        i = (self._n - 1) % self._t.shape[0]
        return int(self._t[i]), self._v[i].copy()

    def ordered(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        size = self._t.shape[0]
        if self._n <= size:
            return self._t[: self._n].copy(), self._v[: self._n].copy()
        start = self._n % size
        return np.roll(self._t, -start), np.roll(self._v, -start, axis=0)

    def since(self, t_ns: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        t, v = self.ordered()
        i = int(np.searchsorted(t, t_ns, side="left"))
        return t[i:], v[i:]

    def count_since(self, t_ns: int) -> int:
        return int(self.since(t_ns)[0].shape[0])


@dataclass(frozen=True, slots=True)
class FrameLabel:
    """The build's label of one matched frame (None: the build drops it, and why)."""

    frame_seq: int
    host_receive_ns: int
    range_mm: float
    collision: int | None
    yaw_rate: float | None
    dropped: str = ""  # "unmatched", "status truncated", ...


@dataclass(frozen=True, slots=True)
class LatestFrame:
    seq: int
    host_receive_ns: int
    jpeg: bytes
    status: str


@dataclass
class AcquisitionTally:
    """Label shares of the frames of one acquisition, as the build counts them."""

    frames: int = 0
    labelled: int = 0
    collision: int = 0
    zero_yaw: int = 0
    labels: dict[int, FrameLabel] = field(default_factory=dict)

    def series(self) -> tuple[NDArray[np.float32], ...]:
        """(frame seq, collision, yaw_rate) by seq; NaN where the build drops the frame."""
        seqs = sorted(self.labels)
        rows = [self.labels[s] for s in seqs]
        nan = float("nan")
        return (
            np.asarray(seqs, dtype=np.float32),
            np.asarray([nan if r.collision is None else r.collision for r in rows], np.float32),
            np.asarray([nan if r.yaw_rate is None else r.yaw_rate for r in rows], np.float32),
        )

    def add(self, label: FrameLabel) -> None:
        self.frames += 1
        self.labels[label.frame_seq] = label
        if label.collision is None or label.yaw_rate is None:
            return
        self.labelled += 1
        self.collision += int(label.collision == 1)
        self.zero_yaw += int(label.yaw_rate == 0.0)


class Monitor:
    """The console's model of the live link (fed by one thread, read by the renderer)."""

    def __init__(
        self,
        config: BuildConfig,
        *,
        blocks: Sequence[LogBlockSpec] = LOG_BLOCKS,
        time_scale: float = 1.0,
    ) -> None:
        self.config = config
        self.time_scale = time_scale
        self.expected_log_hz = sum(1000.0 / b.period_ms for b in blocks) * time_scale
        self.expected_fps = NOMINAL_FPS * time_scale
        self._lock = threading.Lock()
        self._unwrap = EpochTracker(EpochRule())
        self.tof = Ring(SERIES_LEN, 2)  # mm, status
        self.yaw_cmd = Ring(SERIES_LEN, 1)  # deg/s
        self.vbat = Ring(SERIES_LEN, 1)  # V
        self.log_times = Ring(SERIES_LEN, 0)
        self.frame_times = Ring(SERIES_LEN, 0)
        self.range_ticks = Ring(512, 1)  # unwrapped tick
        self.link_series = Ring(SERIES_LEN, 2)  # log %, camera %
        self.path: deque[tuple[float, float, float, int]] = deque(maxlen=PATH_POINTS)
        self.pose: tuple[float, float, float, float] | None = None
        self.latest: LatestFrame | None = None
        self.last_label: FrameLabel | None = None
        self.recent_labels: deque[FrameLabel] = deque(maxlen=RECENT_LABELS)
        self.match_flags: deque[tuple[int, bool]] = deque(maxlen=SERIES_LEN)
        self.log_lines: deque[str] = deque(maxlen=LOG_LINES)
        self.tally: AcquisitionTally | None = None
        self._camera_docs: OrderedDict[int, dict[str, object]] = OrderedDict()
        self._last_path_ns = 0
        self._last_link_ns = 0
        self.frames_seen = 0
        self.samples_seen = 0

    # ------------------------------------------------------------------ feeding
    def add(self, event: LinkEvent) -> None:
        """One link event (sent setpoints are the pilot's: not shown here)."""
        with self._lock:
            if isinstance(event, RadioSample):
                self._sample(event)
            elif isinstance(event, DecodedFrame):
                self._frame(event)
            elif isinstance(event, LogEvent):
                self.log_lines.append(f"{event.level}: {event.text}")

    def _sample(self, s: RadioSample) -> None:
        t = s.host_receive_ns
        self.samples_seen += 1
        self.log_times.append(t)
        v = s.values
        tick, _, _ = self._unwrap.push(s.tick_raw, t)
        if RANGE_VAR in v:
            self.tof.append(t, float(v[RANGE_VAR]), float(v.get(STATUS_VAR, 0)))
            self.range_ticks.append(t, float(tick))
        if YAW_CMD_VAR in v:
            self.yaw_cmd.append(t, float(v[YAW_CMD_VAR]))
        if VBAT_VAR in v:
            self.vbat.append(t, float(v[VBAT_VAR]))
        if all(name in v for name in POSE_VARS):
            x, y, z, yaw = (float(v[name]) for name in POSE_VARS)
            self.pose = (x, y, z, yaw)
            if t - self._last_path_ns >= PATH_STEP_NS / self.time_scale:
                self._last_path_ns = t
                self.path.append((x, y, z, self._collision_now()))
        self._sample_link(t)

    def _frame(self, f: DecodedFrame) -> None:
        self.frames_seen += 1
        self.frame_times.append(f.host_receive_ns)
        self._camera_docs[f.seq] = dict(with_ns_times(json.loads(messages.camera_frame(f))))
        while len(self._camera_docs) > FRAMES_KEPT:
            self._camera_docs.popitem(last=False)
        ok = bool(f.jpeg) and f.status not in (FrameStatus.UNDECODABLE, FrameStatus.TRUNCATED)
        if ok:
            self.latest = LatestFrame(f.seq, f.host_receive_ns, f.jpeg, f.status.value)

    def _sample_link(self, t: int) -> None:
        if t - self._last_link_ns < 100_000_000:
            return
        self._last_link_ns = t
        log_pct, cam_pct = self._rates(t)
        self.link_series.append(t, log_pct, cam_pct)

    def _rates(self, now: int) -> tuple[float, float]:
        since = now - RATE_WINDOW_NS
        logs = self.log_times.count_since(since)
        frames = self.frame_times.count_since(since)
        seconds = RATE_WINDOW_NS / 1e9
        return (
            100.0 * logs / seconds / self.expected_log_hz,
            100.0 * frames / seconds / self.expected_fps,
        )

    def _collision_now(self) -> int:
        last = self.tof.last()
        if last is None:
            return 0
        collision, _ = collision_labels(last[1][:1], last[1][1:2], self.config.collision)
        return int(collision[0])

    def add_matches(self, found: Sequence[MatchMessage]) -> list[FrameLabel]:
        """Label matched frames with the build's code; returns the labels (in frame order)."""
        with self._lock:
            matches = {
                int(str(m.body["frame_seq"])): dict(with_ns_times(dict(m.body))) for m in found
            }
            camera = {s: self._camera_docs[s] for s in matches if s in self._camera_docs}
            labels = self._label(camera, matches)
            for label in labels:
                self.recent_labels.append(label)
                self.match_flags.append((label.host_receive_ns, label.dropped != "unmatched"))
                if self.tally is not None:
                    self.tally.add(label)
            if labels:
                self.last_label = labels[-1]
            return labels

    def _label(
        self, camera: dict[int, dict[str, object]], matches: dict[int, dict[str, object]]
    ) -> list[FrameLabel]:
        table = frame_table(camera, matches)
        if table.empty:
            return []
        kept, _ = label_frames(table, self.config.collision, self.config.yaw)
        labelled = dict(
            zip(
                kept["frame_seq"].to_numpy(dtype=np.int64).tolist(),
                zip(
                    kept["collision"].to_numpy(dtype=np.int64).tolist(),
                    kept["yaw_rate"].to_numpy(dtype=np.float64).tolist(),
                    strict=True,
                ),
                strict=True,
            )
        )
        seqs = table["frame_seq"].to_numpy(dtype=np.int64).tolist()
        host = table["host_receive_ns"].to_numpy(dtype=np.int64).tolist()
        range_mm = table["range_mm"].to_numpy(dtype=np.float64, na_value=np.nan).tolist()
        matched = table["matched"].to_numpy(dtype=bool).tolist()
        status = table["frame_status"].to_numpy(dtype=str).tolist()
        out = []
        for seq, t, mm, ok, st in zip(seqs, host, range_mm, matched, status, strict=True):
            found = labelled.get(seq)
            if found is not None:
                out.append(FrameLabel(seq, t, mm, found[0], found[1]))
            else:
                why = "unmatched" if not ok else f"status {st}"
                out.append(FrameLabel(seq, t, mm, None, None, why))
        return out

    # ------------------------------------------------------------------ acquisitions
    def start_tally(self) -> None:
        with self._lock:
            self.tally = AcquisitionTally()

    def tally_series(self) -> tuple[int, tuple[NDArray[np.float32], ...]] | None:
        """(frames labelled, the running acquisition's label series), or None."""
        with self._lock:
            if self.tally is None:
                return None
            return self.tally.frames, self.tally.series()

    def end_tally(self) -> AcquisitionTally | None:
        with self._lock:
            tally, self.tally = self.tally, None
            return tally

    # ------------------------------------------------------------------ reading
    def window(self, now: int, seconds: float) -> dict[str, NDArray[np.float32]]:
        """Plot series of the last ``seconds`` (at most PLOT_POINTS each): x in seconds before
        ``now`` (negative)."""
        since = now - int(seconds * 1e9)
        with self._lock:
            parts = {
                "tof": self.tof.since(since),
                "yaw": self.yaw_cmd.since(since),
                "vbat": self.vbat.since(since),
                "link": self.link_series.since(since),
            }
        out: dict[str, NDArray[np.float32]] = {}
        for name, (t, v) in parts.items():
            step = max(1, t.shape[0] // PLOT_POINTS)
            t, v = t[::step], v[::step]
            out[f"{name}_x"] = ((t - now) / 1e9).astype(np.float32)
            for k in range(v.shape[1]):
                out[f"{name}_{k}"] = v[:, k].astype(np.float32)
        return out

    def link_status(self, now: int) -> dict[str, float]:
        with self._lock:
            log_pct, cam_pct = self._rates(now)
            since = now - RATE_WINDOW_NS
            fps = self.frame_times.count_since(since) / (RATE_WINDOW_NS / 1e9)
            last = self.frame_times.last()
            age_s = (now - last[0]) / 1e9 if last is not None else float("nan")
            t_ticks, ticks = self.range_ticks.ordered()
            epoch = float(self._unwrap.epoch)
            flags = list(itertools.islice(reversed(self.match_flags), 200))
        rate_hz = drift_ppm = float("nan")
        if t_ticks.shape[0] >= 20:
            t, k = t_ticks.astype(np.float64), ticks[:, 0]
            if np.ptp(t) > 0 and np.ptp(k) > 0:
                slope = float(np.polyfit((t - t[0]) / 1e9, k - k[0], 1)[0])
                rate_hz = slope
                nominal = 1e9 / TICK_PERIOD_NS * self.time_scale
                drift_ppm = (slope / nominal - 1.0) * 1e6
        unmatched = (
            100.0 * sum(1 for _, ok in flags if not ok) / len(flags) if flags else float("nan")
        )
        return {
            "log_pct": log_pct,
            "loss_pct": max(0.0, 100.0 - log_pct),
            "camera_pct": cam_pct,
            "fps": fps,
            "frame_age_s": age_s,
            "tick_hz": rate_hz,
            "drift_ppm": drift_ppm,
            "epoch": epoch,
            "unmatched_pct": unmatched,
        }

    def path_points(self) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        with self._lock:
            pts = list(self.path)
        if not pts:
            return np.zeros((0, 3), np.float32), np.zeros(0, np.int8)
        xyz = np.asarray([(x, y, z) for x, y, z, _ in pts], dtype=np.float32)
        return xyz, np.asarray([c for *_, c in pts], dtype=np.int8)

    def provisional(self) -> tuple[float, int, float, float] | None:
        """(ToF mm, collision, yaw-rate label, yaw deg/s) from the latest samples, by the
        build's rule (the frame's own label follows once it is matched)."""
        with self._lock:
            tof, yaw_cmd = self.tof.last(), self.yaw_cmd.last()
        if tof is None or yaw_cmd is None:
            return None
        mm, dps = float(tof[1][0]), float(yaw_cmd[1][0])
        collision, _ = collision_labels(tof[1][:1], tof[1][1:2], self.config.collision)
        yaw = yaw_rate_labels(np.array([dps]), self.config.yaw)
        return mm, int(collision[0]), float(yaw[0]), dps
