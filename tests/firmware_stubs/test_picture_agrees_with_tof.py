"""Pictures agree with the ToF: when the truth says an obstacle is < 1 m ahead, it fills the
image centre (the centre row looks where the ToF looks)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_stubs.faults import Faults
from firmware_stubs.gap8 import FrameTruth, Gap8, Gap8Config, image_of
from firmware_stubs.world.drone import Drone
from firmware_stubs.world.tof import Tof


def _frames(scenario: str, seconds: float) -> list[tuple[FrameTruth, np.ndarray]]:
    gap8 = Gap8(Drone(scenario, 0, Faults()), Gap8Config())
    out, entropy = [], bytearray()
    for write in gap8.pop_due(int(seconds * 1e9)):
        if write.is_header:  # order A: ... FF D9 | final‖tick | header
            assert write.truth is not None
            out.append((write.truth, image_of(write.data + bytes(entropy[:-8]) + b"\xff\xd9")))
            entropy.clear()
        elif write.data != b"\xff\xd9":
            entropy += write.data
    return out


@pytest.mark.slow
def test_near_obstacles_fill_the_image_centre() -> None:
    frames = _frames("u-turn-stand", 15.0)
    centre = [(t, float(img[110:134, 150:174].mean()), float(img.mean())) for t, img in frames]
    near = [(c, m) for t, c, m in centre if t.ahead == "object" and t.range_true_mm < 1000]
    far_walls = [c for t, c, _ in centre if t.ahead == "wall" and t.range_true_mm > 2000]
    assert len(near) >= 10 and len(far_walls) >= 10
    reference = float(np.median(far_walls))
    # the obstacles are dark panels, the walls are light: the centre patch tells them apart
    # (a few frames see the panel's edge exactly at the centre, blurred by a fast yaw)
    assert np.mean([c < 0.75 * reference for c, _ in near]) >= 0.9, (reference, near)
    assert all(c < 0.95 * reference for c, _ in near), (reference, near)
    assert np.mean([c < m for c, m in near]) >= 0.9  # and darker than the frame around it


def test_tof_reads_what_the_truth_says() -> None:
    drone = Drone("u-turn", 0, Faults())
    for t_ns in range(0, 10_000_000_000, 250_000_000):
        reading = drone.tof.reading_at(t_ns)
        assert reading.update_ns <= t_ns < reading.update_ns + 50_000_000  # 20 Hz, held
        if reading.status == 0:
            assert abs(reading.range_mm - reading.true_mm) < 6 * (4 + 0.006 * reading.true_mm)


def test_tof_status_codes() -> None:
    far = Tof(lambda t: 9.0, seed=1)
    assert far.reading_at(0).status == 4 and far.reading_at(0).range_mm == 4000
    near = [Tof(lambda t: 0.8, seed=s).reading_at(0).status for s in range(400)]
    assert near.count(0) > 380 and set(near) <= {0, 1}  # valid, ~1 % sigma fail
    edge = [Tof(lambda t: 3.9, seed=s).reading_at(0).status for s in range(400)]
    assert 40 < edge.count(2) < 160  # signal fail grows beyond 3 m
