"""The pilot layer: a :class:`~collector.pilot.sources.PilotSource` gives sticks and buttons,
:mod:`collector.pilot.safety` turns them into setpoints, :mod:`collector.pilot.loop` sends them."""
