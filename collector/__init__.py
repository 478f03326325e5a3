"""Stage: recording: talks to the (real or emulated) drone, matches the streams, writes MCAP.
Imports ``formats`` and ``schemas`` only; modules whose docstring starts "Pure" do no I/O."""

__version__ = "0.1.0"
