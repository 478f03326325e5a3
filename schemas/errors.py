"""Pure. The project's error base class.

Every error a user can act on derives from :class:`DronetError`; each package adds its own
subclass in its ``errors.py`` (``RecordingError``, ``DatasetError``...). The CLI prints a
``DronetError`` as one line on stderr and exits 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class DronetError(Exception):
    """A failure caused by input the user can fix (a file, a URI, a config key).

    The message must say what failed, quote the offending value with ``!r`` and say what to do.
    """


class ConfigError(DronetError):
    """A configuration file or option is invalid (unknown key, wrong type, out of range)."""
