"""``[sync] max_uncertainty_ms``: build refuses a recording whose stated sync is too uncertain."""

from __future__ import annotations

from pathlib import Path

import pytest

from labeling.build.config import BuildConfig, parse_config
from labeling.build.writer import check_sync_bound
from labeling.errors import DatasetError

HOST_CLOCK = {"method": "host_clock", "uncertainty_p99_ms": "4.20"}
GPIO_TICK = {"method": "gpio_tick", "uncertainty_p99_ms": "6.12"}


def test_the_bound_is_read_from_the_config() -> None:
    assert parse_config("[sync]\nmax_uncertainty_ms = 5.0\n").sync.max_uncertainty_ms == 5.0
    assert BuildConfig().sync.max_uncertainty_ms is None


def test_a_recording_over_the_bound_is_refused_naming_it_and_its_method() -> None:
    check_sync_bound(Path("a.mcap"), GPIO_TICK, None)  # no bound: anything
    check_sync_bound(Path("a.mcap"), HOST_CLOCK, 5.0)
    with pytest.raises(DatasetError, match=r"'b.mcap'.*gpio_tick.*6.12 ms.*= 5"):
        check_sync_bound(Path("b.mcap"), GPIO_TICK, 5.0)
    with pytest.raises(DatasetError, match="nan ms"):  # says nothing: cannot be trusted
        check_sync_bound(Path("c.mcap"), {}, 5.0)
