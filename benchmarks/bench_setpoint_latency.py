"""Setpoint → emulated motion, measured on the emulator's truth (``emulate --pilot remote``).

A real cflib client arms, takes off and sends 100 Hz hover setpoints with yaw-rate steps
(0 ↔ 60 deg/s every 1.5 s); each setpoint carries its number in the height (0.4 m + n µm), so
the truth's ``setpoints.parquet`` gives its simulated arrival and ``trajectory.parquet`` when
the drone flew it and how the yaw rate followed. Per time scale it prints:

* the setpoint interval at the STM32 (wall ms, p50/p99) and the uplink delay spread (arrival
  minus send, minus the smallest such: p50/p99 wall ms; the absolute one-way delay is that of
  loopback UDP and is not observable without a shared clock);
* arrival → first step flying it (simulated ms; the 100 Hz control period bounds it);
* arrival → yaw rate at 63 % / 90 % of the step (simulated ms; first order τ = 170 ms).

    .venv/bin/python benchmarks/bench_setpoint_latency.py [--time-scales 1 4] [--steps 6]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dronet_collect.flights import start_emulator

BASE_Z_M = 0.4
SEQ_M = 1e-6
STEP_DPS = 60.0
STEP_S = 1.5


def _connect(uri: str) -> Any:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    scf = SyncCrazyflie(uri, cf=Crazyflie())
    opened = threading.Event()

    def run() -> None:
        scf.open_link()
        opened.set()

    threading.Thread(target=run, daemon=True).start()
    if not opened.wait(30.0):
        raise SystemExit(f"cflib could not connect to {uri}")
    return scf


def _fly(time_scale: float, steps: int, root: Path) -> dict[str, float]:
    emu = start_emulator(
        ["--pilot", "remote", "--scenario", "corridor-straight", "--time-scale", str(time_scale)],
        root / "truth",
        root / "emulator.log",
        program=[sys.executable, "-m", "firmware_stubs"],
    )
    scf = _connect(emu.radio_uri)
    cf = scf.cf
    period_s = 0.01 / time_scale  # 100 Hz of simulated time
    sends: list[int] = []
    try:
        for _ in range(50):  # refused until the supervisor's pre-flight checks have passed
            cf.supervisor.send_arming_request(True)
            time.sleep(0.1)
            if cf.supervisor.read_bitfield() & 0x02:
                break
        time.sleep(0.1)
        t0 = time.monotonic()
        n = 0
        total_s = (2.0 + steps * STEP_S) / time_scale
        while (elapsed := time.monotonic() - t0) < total_s:
            sim_s = elapsed * time_scale
            phase = int((sim_s - 2.0) // STEP_S)
            yaw = STEP_DPS if sim_s >= 2.0 and phase % 2 == 0 else 0.0
            sends.append(time.monotonic_ns())
            cf.commander.send_hover_setpoint(0.0, 0.0, yaw, BASE_Z_M + SEQ_M * n)
            n += 1
            time.sleep(max(0.0, t0 + n * period_s - time.monotonic()))
        cf.commander.send_stop_setpoint()
        time.sleep(0.2)
    finally:
        scf.close_link()
    emu.stop()
    sp = pd.read_parquet(emu.truth / "setpoints.parquet")
    traj = pd.read_parquet(emu.truth / "trajectory.parquet")
    ours = sp[(sp["kind"] == "hover")].reset_index(drop=True)
    seq = np.round((ours["z_m"].to_numpy() - BASE_Z_M) / SEQ_M).astype(int)
    arrival = ours["t_ns"].to_numpy()
    send = np.asarray(sends)[seq]
    skew = arrival / time_scale - send  # wall ns, up to a constant clock offset
    interval = np.diff(arrival) / time_scale / 1e6
    yaw_cmd = ours["yaw_rate_dps"].to_numpy()
    t = traj["t_ns"].to_numpy()
    rate = np.degrees(traj["yaw_rate_rps"].to_numpy())
    flown = traj["sp_yaw_rate_dps"].to_numpy()
    pickup: list[float] = []
    rise63: list[float] = []
    rise90: list[float] = []
    for i in np.flatnonzero(np.diff(yaw_cmd) != 0) + 1:
        t_a, target, start = int(arrival[i]), yaw_cmd[i], yaw_cmd[i - 1]
        after = t > t_a
        k = np.flatnonzero(after & (flown == target))
        if not len(k):
            continue
        pickup.append((t[k[0]] - t_a) / 1e6)
        frac = (rate - start) / (target - start)
        for out, level in ((rise63, 0.632), (rise90, 0.9)):
            j = np.flatnonzero(after & (frac >= level))
            if len(j):
                out.append((t[j[0]] - t_a) / 1e6)
    return {
        "setpoints": float(len(ours)),
        "interval_p50_ms": float(np.percentile(interval, 50)),
        "interval_p99_ms": float(np.percentile(interval, 99)),
        "uplink_spread_p50_ms": float(np.percentile(skew - skew.min(), 50) / 1e6),
        "uplink_spread_p99_ms": float(np.percentile(skew - skew.min(), 99) / 1e6),
        "steps": float(len(pickup)),
        "arrival_to_flown_ms": float(np.mean(pickup)),
        "arrival_to_63pc_ms": float(np.mean(rise63)),
        "arrival_to_90pc_ms": float(np.mean(rise90)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--time-scales", type=float, nargs="+", default=[1.0, 4.0])
    parser.add_argument("--steps", type=int, default=6)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for i, scale in enumerate(args.time_scales):
            root = Path(tmp) / f"run{i}"
            row = _fly(scale, args.steps, root)
            print(f"time scale {scale:g}x: " + ", ".join(f"{k} {v:.1f}" for k, v in row.items()))


if __name__ == "__main__":
    main()
