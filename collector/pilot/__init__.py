"""The pilot layer: who flies the drone while the recorder records.

A :class:`~collector.pilot.sources.PilotSource` (gamepad, keyboard, browser keys, autopilot) gives
stick and button state; :mod:`collector.pilot.safety` turns it into setpoints and owns the flight
phase; :mod:`collector.pilot.loop` sends them through cflib's ``Commander`` at a steady rate.
"""
