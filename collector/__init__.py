"""Stage: recording. Talks to the (real or emulated) drone, matches the streams, writes MCAP.

May import: ``formats``, ``schemas``; never ``labeling`` or ``firmware_stubs`` (they meet
through files whose shape ``schemas`` defines). Modules whose docstring starts "Pure" do no I/O.
"""

__version__ = "0.1.0"
