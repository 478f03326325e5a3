"""Hypothesis settings for every property test.

The test command's runs are reproducible: each property test explores the same derandomized
examples every time (no example database), so a CI failure always reproduces on a laptop and a
landing never depends on luck. Timing health checks and deadlines are off: tests check
behaviour, not speed, and CI shares two cores. ``make fuzz`` (``DRONET_FUZZ_EXAMPLES=N``) loads
the ``fuzz`` profile instead: random seeds and many more examples, for finding new bugs.
Hugging Face's libraries are kept off the network (set before any test imports them).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_DATASETS_OFFLINE"] = "1"

_QUIET = [HealthCheck.too_slow, HealthCheck.data_too_large]
settings.register_profile(
    "reproducible", derandomize=True, database=None, deadline=None, suppress_health_check=_QUIET
)
settings.register_profile(
    "fuzz", derandomize=False, database=None, deadline=None, suppress_health_check=_QUIET
)
settings.load_profile("fuzz" if os.environ.get("DRONET_FUZZ_EXAMPLES") else "reproducible")


def property_settings(examples: int) -> settings:
    """Settings of a property test: ``examples`` in the test command, ``DRONET_FUZZ_EXAMPLES``
    in ``make fuzz`` (the loaded profile gives the rest)."""
    campaign = os.environ.get("DRONET_FUZZ_EXAMPLES")
    return settings(max_examples=int(campaign) if campaign else examples)
