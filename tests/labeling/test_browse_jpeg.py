"""Recorded JPEG bytes reach viser as they are (no decode and re-encode per frame step)."""

from __future__ import annotations

from collections.abc import Iterator
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import viser

from labeling.browse.view import show_jpeg

JPEG = cv2.imencode(".jpg", np.tile(np.arange(324, dtype=np.uint8), (244, 1)))[1].tobytes()


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_the_installed_viser_takes_the_bytes_as_they_are(server: viser.ViserServer) -> None:
    image = server.gui.add_image(np.zeros((244, 324, 3), np.uint8), format="jpeg")
    frustum = server.scene.add_camera_frustum("/cam", fov=1.0, aspect=324 / 244)
    # fails when a viser release renames the fields: then every step decodes and re-encodes
    assert show_jpeg(image, JPEG)
    assert show_jpeg(frustum, JPEG, frustum=True)
    assert image._data == JPEG and frustum._image_data == JPEG


def test_a_viser_without_those_fields_gets_the_decoded_frame() -> None:
    handle = SimpleNamespace(image=None)
    assert not show_jpeg(handle, JPEG)
    assert handle.image.shape == (244, 324, 3) and handle.image.dtype == np.uint8
