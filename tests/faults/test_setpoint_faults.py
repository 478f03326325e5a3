"""Fault-matrix rows of the setpoint path: cflib flies ``emulate --pilot remote`` at 100 Hz while
the uplink loses, duplicates or reorders setpoints (``--fault setpoint_*``); judged on truth.

Each hover setpoint carries its sequence number in the height (z = 0.4 m + seq µm), so the truth
tells which one the STM32 got and which one it flew at every step. Per row:

* every setpoint sent is accounted for: received = sent − lost + duplicated (faults.json);
* the drone never levels out or cuts its motors (no 500 ms gap at these rates) and never crashes;
* what it flies is what was sent: the flown yaw rate is the one of the flown sequence number;
  with reordering some steps fly an older setpoint than one already received (``stale``).

The table is printed; SETPOINT_FAULTS_WRITE=1 writes it into docs/reliability.md.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tests.firmware_stubs.conftest import start_emulator
from tests.firmware_stubs.test_emulate_commander import connected, send_every, take_off

pytestmark = pytest.mark.slow

ROWS: dict[str, list[str]] = {
    "none": [],
    "setpoints lost 30 %": ["--fault", "setpoint_loss=0.3"],
    "setpoints duplicated 30 %": ["--fault", "setpoint_dup=0.3"],
    "setpoints reordered 30 %": ["--fault", "setpoint_reorder=0.3"],
}
BASE_Z_M = 0.4
SEQ_M = 1e-6
REPORT = Path(__file__).resolve().parents[2] / "docs" / "reliability.md"
BEGIN, END = "<!-- setpoint-faults:begin -->", "<!-- setpoint-faults:end -->"


@dataclass(frozen=True, slots=True)
class Row:
    fault: str
    sent: int  # numbered hover setpoints the client sent
    received: int  # ...that the STM32 got (duplicates twice)
    uplink_sent: int  # every port-3/7 packet sent (take-off, numbered, stop, close_link's)
    uplink_received: int
    lost: int
    duplicated: int
    reordered: int
    max_gap_ms: float  # longest wait between two numbered setpoints at the STM32 (simulated)
    stale_steps: int  # 10 ms steps flying an older setpoint than the newest received
    yaw_as_sent: bool
    levelled_out: int  # steps not in state "flying" while the numbered setpoints ran
    motors_off_steps: int
    crashes: int
    late: int  # packets that arrived after their step had been computed (must be 0)


def _yaw_dps(seq: int) -> float:
    return float((seq // 40) % 5 * 20 - 40)  # -40..40 deg/s, a new value every 0.4 s


def _fly(tmp_path: Path, name: str) -> Row:
    emu = start_emulator(tmp_path / name.replace(" ", "_").replace("%", "pc"), "--pilot",
                         "remote", "--scenario", "corridor-straight", *ROWS[name])  # fmt: skip
    sent = [0]
    uplink = [0]  # every packet sent on ports 3 and 7

    def hover(_t: float) -> None:
        seq = sent[0]
        cf.commander.send_hover_setpoint(0.0, 0.0, _yaw_dps(seq), BASE_Z_M + SEQ_M * seq)
        sent[0] += 1

    with connected(emu.radio_uri) as cf:
        send = cf.send_packet

        def counted(pk: Any, *args: Any, **kwargs: Any) -> None:
            if pk.port in (3, 7):
                uplink[0] += 1
            send(pk, *args, **kwargs)

        cf.send_packet = counted  # the commander's packets (and close_link's) are counted
        take_off(cf, height_m=BASE_Z_M - 0.02)  # not mistaken for a numbered setpoint
        send_every(0.01, 4.0, hover)
        for _ in range(5):
            cf.commander.send_stop_setpoint()
            time.sleep(0.01)
        time.sleep(0.3)
    assert emu.stop() == 0, emu.log_tail()
    traj = pd.read_parquet(emu.truth / "trajectory.parquet")
    setpoints = pd.read_parquet(emu.truth / "setpoints.parquet")
    injected = json.loads((emu.truth / "faults.json").read_text())
    events = pd.read_parquet(emu.truth / "events.parquet")
    ours = setpoints[(setpoints["kind"] == "hover") & (setpoints["z_m"] > BASE_Z_M - SEQ_M / 2)]
    seq_rx = np.round((ours["z_m"].to_numpy() - BASE_Z_M) / SEQ_M).astype(int)
    start = int(ours["t_ns"].min())
    end = int(setpoints[setpoints["kind"] == "stop"]["t_ns"].min())
    flown = traj[(traj["t_ns"] > start) & (traj["t_ns"] <= end)]
    seq_flown = np.round((flown["sp_z_m"].to_numpy() - BASE_Z_M) / SEQ_M).astype(int)
    newest = np.maximum.accumulate(seq_rx)
    t_rx = ours["t_ns"].to_numpy()
    newest_at = newest[np.searchsorted(t_rx, flown["t_ns"].to_numpy(), side="left") - 1]
    numbered = seq_flown >= 0  # (a held-back take-off setpoint may still be flown: stale)
    yaw_flown = flown["sp_yaw_rate_dps"].to_numpy()[numbered]
    return Row(
        fault=name,
        sent=sent[0],
        received=len(ours),
        uplink_sent=uplink[0],
        uplink_received=int(setpoints["port"].isin([3, 7]).sum()),
        lost=int(injected.get("setpoints_lost", 0)),
        duplicated=int(injected.get("setpoints_duplicated", 0)),
        reordered=int(injected.get("setpoints_reordered", 0)),
        max_gap_ms=round(float(np.diff(t_rx).max()) / 1e6, 1),
        stale_steps=int((seq_flown < newest_at).sum()),
        yaw_as_sent=bool(np.array_equal(yaw_flown, [_yaw_dps(s) for s in seq_flown[numbered]])),
        levelled_out=int((flown["state"] != "flying").sum()),
        motors_off_steps=int((~flown["motors_on"]).sum()),
        crashes=int((events["kind"] == "crash").sum()),
        late=int(injected.get("setpoints_late", 0)),
    )


def test_setpoint_fault_matrix(tmp_path: Path) -> None:
    rows = [_fly(tmp_path, name) for name in ROWS]
    names = [f.name for f in fields(Row)]
    table = "\n".join(
        ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
        + ["| " + " | ".join(str(getattr(r, n)) for n in names) + " |" for r in rows]
    )
    print("\n" + table)
    if os.environ.get("SETPOINT_FAULTS_WRITE") == "1":
        text = REPORT.read_text()
        head, _, rest = text.partition(BEGIN)
        _, _, tail = rest.partition(END)
        REPORT.write_text(f"{head}{BEGIN}\n{table}\n{END}{tail}")
    for row in rows:
        assert row.uplink_received == row.uplink_sent - row.lost + row.duplicated, row
        assert row.levelled_out == row.motors_off_steps == row.crashes == 0, row
        assert row.yaw_as_sent and row.late == 0, row
        if "lost" in row.fault:
            assert row.lost > 0, row
        else:  # a reordered packet still held when the link closed never arrived: lost
            assert row.lost <= ("reordered" in row.fault), row
        assert (row.duplicated > 0) == ("duplicated" in row.fault), row
        assert (row.reordered > 0) == ("reordered" in row.fault), row
        assert (row.stale_steps > 0) == ("reordered" in row.fault), row
