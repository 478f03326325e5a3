"""Pure. :class:`DronetError`, the base of every error a user can act on (one stderr line, exit 2);
each package subclasses it in its ``errors.py``."""

from __future__ import annotations


class DronetError(Exception):
    """A failure caused by input the user can fix (a file, a URI, a config key).

    The message must say what failed, quote the offending value with ``!r`` and say what to do.
    """


class ConfigError(DronetError):
    """A configuration file or option is invalid (unknown key, wrong type, out of range)."""
