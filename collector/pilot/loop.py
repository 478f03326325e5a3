"""Adapter. The setpoint loop: one thread reads the pilot source, steps the safety machine and sends
through cflib's ``Commander`` at 100 Hz of drone time on absolute deadlines; stopping kills."""

from __future__ import annotations

import contextlib
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from collector.pilot.controls import (
    NOTIFY_STOP,
    STOP,
    ArmRequest,
    Command,
    Controls,
    PilotEvent,
    Setpoint,
    SetpointKind,
)
from collector.pilot.safety import FlightPhase, FlightSafety
from collector.pilot.sources import PilotSource
from schemas.json_time import time_json

RATE_HZ = 100.0  # cfclient's input read period, 10 ms
PORT_SUPERVISOR = 9  # CRTP ports of the arm replies
PORT_PLATFORM = 13
STOP_JOIN_S = 3.0


class CommanderLink(Protocol):
    """Where commands go: the recorder's one cflib link."""

    def generation(self) -> int | None:
        """None while the link is down; a new number after every reconnect."""
        ...

    def send(self, command: Command) -> None: ...

    def drone_armed(self) -> bool | None:
        """The drone's answer to the latest arm request sent (its ``is_armed``), None while
        there is none."""
        ...


class CflibLink:
    """A :class:`CommanderLink` over the ``Crazyflie`` a provider returns (None: no link).

    Arm replies are read on both ports the firmware answers on: supervisor 9/1 ``[0x81,
    success, is_armed]`` and the legacy platform 13/0 ``[0x01, success, is_armed]``.
    """

    def __init__(self, provider: Callable[[], tuple[int, Any] | None]) -> None:
        self._provider = provider
        self._listened: Any = None  # the Crazyflie whose replies are read
        self._armed: bool | None = None

    def generation(self) -> int | None:
        current = self._provider()
        return None if current is None else current[0]

    def send(self, command: Command) -> None:
        current = self._provider()
        if current is None:
            return
        cf = current[1]
        if isinstance(command, ArmRequest):
            self._listen(cf)
            self._armed = None
        send_command(cf, command)

    def drone_armed(self) -> bool | None:
        return self._armed

    def _listen(self, cf: Any) -> None:
        if cf is self._listened:
            return
        self._listened = cf
        cf.add_port_callback(PORT_SUPERVISOR, self._reply)
        cf.add_port_callback(PORT_PLATFORM, self._reply)

    def _reply(self, packet: Any) -> None:
        """cflib's receive thread: an arm reply sets the answer."""
        data = bytes(packet.data)
        port, channel = packet.port, packet.channel
        arm_reply = (port == PORT_SUPERVISOR and channel == 1 and data[:1] == b"\x81") or (
            port == PORT_PLATFORM and channel == 0 and data[:1] == b"\x01"
        )
        if arm_reply and len(data) >= 3:
            self._armed = data[1] != 0 and data[2] != 0


def send_command(cf: Any, command: Command) -> None:
    """One command through a cflib ``Crazyflie`` (yaw + = left in, as each packet wants out)."""
    if isinstance(command, ArmRequest):
        supervisor = getattr(cf, "supervisor", None)  # cflib >= 0.1.31; older: the platform
        (supervisor or cf.platform).send_arming_request(command.arm)
        return
    commander = cf.commander
    kind = command.kind
    if kind is SetpointKind.HOVER:
        commander.send_hover_setpoint(
            command.vx_mps, command.vy_mps, command.yaw_rate_dps, command.z_m
        )
    elif kind is SetpointKind.RPYT:
        # the legacy RPYT decoder negates yaw (crtp_commander_rpyt.c): right stick = + here
        commander.send_setpoint(
            command.roll_deg, command.pitch_deg, -command.yaw_rate_dps, command.thrust
        )
    elif kind is SetpointKind.STOP:
        commander.send_stop_setpoint()
    else:
        commander.send_notify_setpoint_stop()


@dataclass(frozen=True, slots=True)
class SentSetpoint:
    """One command as it left the host (``/pilot/setpoint``)."""

    seq: int
    host_send_ns: int  # time.time_ns() right after the send call returned
    command: Command
    phase: FlightPhase
    controls: Controls
    source: str


class SetpointLoop:
    """Runs the pilot until :meth:`stop`; ``on_sent`` and ``on_event`` run on the loop thread
    (keep them quick: queue the values)."""

    def __init__(
        self,
        source: PilotSource,
        safety: FlightSafety,
        link: CommanderLink,
        *,
        on_sent: Callable[[SentSetpoint], None],
        on_event: Callable[[str, str], None],
        rate_hz: float = RATE_HZ,
        time_scale: float = 1.0,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.source = source
        self.safety = safety
        self.link = link
        self.period_ns = round(1e9 / (rate_hz * time_scale))
        self._time_scale = time_scale
        self._on_sent = on_sent
        self._on_event = on_event
        self._clock_ns = clock_ns
        self._stop_reason: str | None = None
        self._wake = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pilot-loop", daemon=True)
        self.seq = 0
        self.crashed = False
        self.skipped_periods = 0  # periods never sent: the loop was more than a period behind
        self.restarts = 0  # times the grid restarted from now after such a skip

    def start(self) -> None:
        self._thread.start()

    def request_stop(self, reason: str) -> None:
        """Start the kill at the next period, now (never blocks: fine in a signal handler)."""
        if self._stop_reason is None:
            self._stop_reason = reason
        self._wake.set()

    def stop(self, reason: str) -> None:
        """Kill (the safety layer's stop sequence), then end the thread. Idempotent."""
        self.request_stop(reason)
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=STOP_JOIN_S)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    # ------------------------------------------------------------------------------ thread
    def _device_ns(self, now_ns: int) -> int:
        """The safety layer integrates in the drone's time (``time_scale`` x the host's)."""
        return round(now_ns * self._time_scale)

    def _run(self) -> None:
        killed = False
        next_ns = self._clock_ns()
        try:
            while True:
                now = self._clock_ns()
                if self._stop_reason is not None and not killed:
                    killed = True
                    self._wake.clear()
                    step = self.safety.kill(self._device_ns(now), self._stop_reason)
                    controls = Controls()
                else:
                    controls = self.source.controls(now)
                    step = self.safety.step(
                        self._device_ns(now),
                        controls,
                        self.link.generation(),
                        self.link.drone_armed(),
                    )
                for event in step.events:
                    self._on_event(event.level, event.text)
                for command in step.commands:
                    self._send(command, controls)
                self.source.on_phase(self.safety.phase)
                if killed and not self.safety.stopping:
                    return
                next_ns += self.period_ns
                now = self._clock_ns()
                if next_ns < now - self.period_ns:  # more than a period behind: skip, no burst
                    self.skipped_periods += (now - next_ns) // self.period_ns
                    self.restarts += 1
                    next_ns = now
                if next_ns > now:
                    self._wake.wait((next_ns - now) * 1e-9)
                    if self._stop_reason is not None and not killed:
                        next_ns = self._clock_ns()
        except Exception as err:  # noqa: BLE001 - any bug here must still stop the motors
            self.crashed = True
            self._crash_stop(err)

    def _send(self, command: Command, controls: Controls) -> None:
        self.link.send(command)
        sent = SentSetpoint(
            self.seq, time.time_ns(), command, self.safety.phase, controls, self.source.name
        )
        self.seq += 1
        self._on_sent(sent)

    def _crash_stop(self, err: BaseException) -> None:
        """The fallback kill: stop setpoints straight to the link, whatever state is broken."""
        where = traceback.extract_tb(err.__traceback__)[-1] if err.__traceback__ else None
        at = f" at {where.filename.rsplit('/', 1)[-1]}:{where.lineno}" if where else ""
        with contextlib.suppress(Exception):
            self._on_event(
                "error",
                f"pilot: the pilot loop crashed ({type(err).__name__}: {err}{at}); "
                "stopping the motors",
            )
        kill_s = self.safety.limits.kill_stop_s
        deadline = self._clock_ns() + int(kill_s * 1e9 / self._time_scale)
        while self._clock_ns() < deadline:
            with contextlib.suppress(Exception):
                self.link.send(STOP)
            time.sleep(self.period_ns * 1e-9)
        for command in (NOTIFY_STOP, ArmRequest(False)):
            with contextlib.suppress(Exception):
                self.link.send(command)
        self.safety.phase = FlightPhase.KILLED


def describe(command: Command) -> dict[str, Any]:
    """The command's fields of a ``/pilot/setpoint`` message."""
    if isinstance(command, ArmRequest):
        return {"kind": "arm" if command.arm else "disarm"}
    out: dict[str, Any] = {"kind": command.kind.value}
    if command.kind is SetpointKind.HOVER:
        out |= {
            "vx_mps": command.vx_mps,
            "vy_mps": command.vy_mps,
            "yaw_rate_dps": command.yaw_rate_dps,
            "z_m": command.z_m,
        }
    elif command.kind is SetpointKind.RPYT:
        out |= {
            "roll_deg": command.roll_deg,
            "pitch_deg": command.pitch_deg,
            "yaw_rate_dps": command.yaw_rate_dps,
            "thrust": command.thrust,
        }
    return out


def setpoint_message(sent: SentSetpoint) -> dict[str, Any]:
    """The ``/pilot/setpoint`` message of one sent command (schemas/json/PilotSetpoint.json)."""
    c = sent.controls
    return {
        "seq": sent.seq,
        "host_send_time": time_json(sent.host_send_ns),
        **describe(sent.command),
        "phase": sent.phase.value,
        "source": sent.source,
        "stick": {
            "yaw": c.yaw,
            "pitch": c.pitch,
            "roll": c.roll,
            "thrust": c.thrust,
            "connected": c.connected,
        },
    }


__all__ = [
    "RATE_HZ",
    "CflibLink",
    "CommanderLink",
    "PilotEvent",
    "SentSetpoint",
    "Setpoint",
    "SetpointLoop",
    "describe",
    "send_command",
    "setpoint_message",
]
