"""Stage: recording. Talks to the (real or emulated) drone, matches the streams, writes MCAP.

Radio client (cflib), camera client (TCP), the GPIO clock model and matcher (``sync``, pure), the
crash-safe MCAP recorder, ``inspect`` and ``recover``. ``collector.cli`` is the root of the
``dronet-collect`` command and composes the other packages' sub-apps; apart from that root (and
``collector.demo``, which drives the whole pipeline), ``collector`` never imports ``labeling`` or
``firmware_stubs``: they meet through files whose shape ``schemas`` defines.

May import: ``schemas``. I/O: yes, in its adapter modules; modules whose docstring starts with
"Pure" do none (checked by import-linter).
"""

__version__ = "0.1.0"
