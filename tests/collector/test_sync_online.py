"""The online matcher gives the offline matches whatever the interleaving, in bounded memory."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from collector.sync import SyncConfig, SyncEngine, synchronise
from collector.sync.match import SyncMatch
from tests.collector.test_sync_sim import SimConfig, SimRecording, simulate

MS = 1_000_000


def _replay(
    rec: SimRecording, config: SyncConfig, camera_lag_ns: int, poll_every: int
) -> tuple[list[SyncMatch], int]:
    """Feed the engine as a recorder would: both streams by arrival, polling as it goes."""
    engine = SyncEngine([t.spec for t in rec.states], config)
    events: list[tuple[int, int, int, int]] = []
    for b, table in enumerate(rec.states):
        events += [(int(h), 0, b, r) for r, h in enumerate(table.host_ns.tolist())]
    events += [(int(h) + camera_lag_ns, 1, 0, j) for j, h in enumerate(rec.frames.host_ns.tolist())]
    events.sort()
    out: list[SyncMatch] = []
    peak = 0
    for i, (_, kind, b, r) in enumerate(events):
        if kind == 0:
            t = rec.states[b]
            values = {name: float(col[r]) for name, col in t.values.items()}
            engine.push_state(t.spec.name, int(t.tick_raw[r]), int(t.host_ns[r]), values)
        else:
            f = rec.frames
            engine.push_frame(
                int(f.seq[r]), int(f.tick[r]), int(f.host_ns[r]), float(f.shift_px[r]), True
            )
        if i % poll_every == 0:
            out += engine.poll()
            peak = max(peak, engine.buffered())
    return out + engine.finish(), peak


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    camera_lag_ms=st.sampled_from([0, 5, 300]),
    poll_every=st.sampled_from([1, 13, 97]),
    faults=st.sampled_from(["none", "radio", "reboot"]),
)
def test_online_equals_offline(seed: int, camera_lag_ms: int, poll_every: int, faults: str) -> None:
    cfg = SimConfig(
        duration_s=14,
        loss=0.05 if faults == "radio" else 0.0,
        duplicates=0.02 if faults == "radio" else 0.0,
        reorder=0.01 if faults == "radio" else 0.0,
        frame_drop=0.1 if faults == "radio" else 0.0,
        reboot_at_s=7.0 if faults == "reboot" else None,
    )
    rec = simulate(cfg, np.random.default_rng(seed))
    config = SyncConfig(latency_pairs=60)  # estimated, frozen after 60 turning pairs
    online, _ = _replay(rec, config, camera_lag_ms * MS, poll_every)
    offline = synchronise(rec.frames, rec.states, config)
    assert online == list(offline.matches)
    assert len(online) == rec.frames.seq.size


def test_online_equals_offline_when_the_offset_is_decided_mid_flight() -> None:
    """A reboot early enough that the new epoch's offset is decided from its first 64 frames
    while the recording goes on (not at its end); online the decision waits for those frames
    and their segments' samples, whatever the camera lag and polling."""
    rec = simulate(SimConfig(duration_s=24, reboot_at_s=4.0, loss=0.05), np.random.default_rng(3))
    config = SyncConfig(latency_ns=45 * MS)
    offline = synchronise(rec.frames, rec.states, config)
    (decided,) = offline.summary.offsets
    assert decided[0] == 1 and "/64 frames" in decided[1]
    after = rec.frame_exposure_ns > (4.0 + 3.6 + 0.5) * 1e9
    assert sum(m.matched for m, a in zip(offline.matches, after, strict=True) if a) > 100
    for lag_ms, poll_every in ((0, 1), (300, 13), (1500, 97)):
        online, _ = _replay(rec, config, lag_ms * MS, poll_every)
        assert online == list(offline.matches), (lag_ms, poll_every)


def test_buffers_stay_bounded_once_calibrated() -> None:
    rec = simulate(SimConfig(duration_s=90), np.random.default_rng(4))
    config = SyncConfig(latency_ns=45 * MS)
    online, peak = _replay(rec, config, 0, 50)
    total = sum(t.tick_raw.size for t in rec.states) + rec.frames.seq.size
    assert len(online) == rec.frames.seq.size
    assert peak < 6000 < total  # ~4 s of messages, not the 90 s recording


def test_a_camera_lagging_beyond_the_hold_gives_unmatched_frames_not_a_crash() -> None:
    """The recorder's decoder can fall seconds behind the socket on a loaded host: frames reach
    the matcher with their (socket) receive times after the radio has passed them by more than
    ``hold_host_ns`` plus the late-frame slack, so their segment was placed without them. Such
    a frame once joined the next segment's frames and ``zip(..., strict=True)`` raised in the
    clock stage (a recorder crash, final_4b row): unmatched; every frame
    still gets one match, and what is matched online is offline's match up to the latency fit
    (which saw fewer frames: ~2 ms here)."""
    rec = simulate(SimConfig(duration_s=14), np.random.default_rng(1))
    config = SyncConfig(latency_pairs=60)
    offline = {m.frame_seq: m for m in synchronise(rec.frames, rec.states, config).matches}
    for lag_s in (4, 6):
        online, _ = _replay(rec, config, lag_s * 1000 * MS, 1)
        assert sorted(m.frame_seq for m in online) == sorted(offline)
        matched = [m for m in online if m.matched]
        assert len(matched) < len(online)  # some frames came after their segment
        assert all(
            abs(m.t_exposure_ns - offline[m.frame_seq].t_exposure_ns) < 5 * MS for m in matched
        )
