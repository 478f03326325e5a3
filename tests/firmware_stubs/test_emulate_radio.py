"""Real cflib (udp:// driver, >= 0.1.32) against the emulated STM32 over loopback UDP."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
import pytest

from schemas.wire import LOG_BLOCKS, LOG_TICK_MODULUS
from tests.firmware_stubs.conftest import RunningEmulator
from tests.firmware_stubs.stream_client import robust_rate

pytestmark = pytest.mark.slow


def _open(uri: str) -> tuple[Any, float]:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    scf = SyncCrazyflie(uri, cf=Crazyflie())
    opened = threading.Event()
    t0 = time.monotonic()

    def run() -> None:
        scf.open_link()  # SyncCrazyflie has no timeout over UDP (crtp-udp.md §2)
        opened.set()

    threading.Thread(target=run, daemon=True).start()
    assert opened.wait(10.0), "open_link did not return"
    return scf, time.monotonic() - t0


def test_cflib_connects_and_two_100hz_blocks_match_the_truth(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    from cflib.crazyflie.log import LogConfig

    emu = emulator_factory("--scenario", "u-turn", "--seed", "3")
    scf, connect_s = _open(emu.radio_uri)
    received: dict[str, list[tuple[int, dict[str, float], int]]] = {}
    configs = []
    try:
        assert connect_s < 1.0, f"connect took {connect_s:.3f} s"
        scf.wait_for_params()  # fully_connected fires: the param TOC is answered
        for spec in LOG_BLOCKS[:2]:  # range + state, both 100 Hz
            lc = LogConfig(spec.name, period_in_ms=spec.period_ms)
            for name in spec.variables:
                lc.add_variable(name)
            received[spec.name] = []
            lc.data_received_cb.add_callback(
                lambda ts, data, conf: received[conf.name].append(
                    (ts, dict(data), time.monotonic_ns())
                )
            )
            scf.cf.log.add_config(lc)
            configs.append(lc)
        for lc in configs:
            lc.start()
        # 3 s of samples at 100 Hz and a little more; a busy machine that runs the emulator
        # behind its schedule takes longer to produce them (loss is judged on truth below)
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and min(len(r) for r in received.values()) < 320:
            time.sleep(0.1)
        for lc in configs:
            lc.stop()
        time.sleep(0.3)  # what a loaded machine still has in flight
    finally:
        scf.close_link()
    assert emu.stop() == 0
    truth = pd.read_parquet(emu.truth / "samples.parquet")
    for lc in configs:
        got = received[lc.name]
        rows = truth[truth["block"] == lc.id].reset_index(drop=True)
        assert len(rows) >= len(got) > 0
        # 3 s of logging at 100 Hz (simulated time of the samples, so a busy machine that
        # delays delivery a little does not count as loss)
        sample_ns = rows["true_ns"].to_numpy()[: len(got)]
        in_window = int(np.sum(sample_ns < sample_ns[0] + 3_000_000_000))
        assert in_window >= 0.95 * 300, f"{lc.name}: {in_window} packets in 3 s at 100 Hz"
        # loopback UDP keeps order: the i-th packet is the i-th truth row of that block
        for i, (ts, values, _) in enumerate(got):
            row = rows.iloc[i]
            assert ts == int(row["tick"]) % LOG_TICK_MODULUS
            for name, value in values.items():
                assert value == pytest.approx(row[name], rel=1e-6, abs=1e-6), (lc.name, i, name)
        # ticks advance at the clock model's rate (15 ms · (1 + 80 ppm) + 40 µs) ± 1 %
        rate = robust_rate([ts for ts, _, _ in got], [h for _, _, h in got])
        assert rate == pytest.approx(1e9 / (15e6 * (1 + 80e-6) + 40e3), rel=0.01)
    # the pose moves: the world is not static
    state = truth[truth["block"] == configs[1].id]
    assert np.ptp(state["stateEstimate.x"]) > 0.5


def test_scan_probe_is_answered_without_adopting_the_prober(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    import socket

    emu = emulator_factory()
    port = int(emu.radio_uri.rsplit(":", 1)[1])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(2.0)
        sock.connect(("127.0.0.1", port))
        sock.send(b"\xff")
        assert sock.recv(64) == b"\xff"
        sock.send(b"\xfd\x00")  # LINKCTRL source: the magic string, zero padded
        assert sock.recv(64) == b"\xf1" + b"Bitcraze Crazyflie".ljust(30, b"\0")
    assert emu.stop() == 0


def test_reboot_that_drops_the_link_is_seen_by_cflib_and_a_reconnect_works(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    from cflib.crazyflie.log import LogConfig

    emu = emulator_factory(
        "--fault", "stm32_reboot_s=1.5", "--fault", "stm32_reboot_drops_link=1",
        "--fault", "stm32_reboot_ms=500",
    )  # fmt: skip
    scf, _ = _open(emu.radio_uri)
    lost = threading.Event()
    scf.cf.connection_lost.add_callback(lambda uri, msg: lost.set())
    scf.cf.disconnected.add_callback(lambda uri: lost.set())
    assert lost.wait(5.0), "cflib never noticed the reboot"
    scf.close_link()
    time.sleep(0.6)  # the STM32 is back after 500 ms
    scf, _ = _open(emu.radio_uri)
    ticks: list[int] = []
    try:
        lc = LogConfig("range", period_in_ms=10)
        lc.add_variable("range.front")
        lc.data_received_cb.add_callback(lambda ts, data, conf: ticks.append(ts))
        scf.cf.log.add_config(lc)
        lc.start()
        time.sleep(1.0)
    finally:
        scf.close_link()
    assert emu.stop() == 0
    assert len(ticks) > 50
    assert max(ticks) < 100  # the new epoch counts from 0 again (the GAP8's is near 150+)
    truth = pd.read_parquet(emu.truth / "samples.parquet")
    assert set(truth["epoch"]) == {1}
