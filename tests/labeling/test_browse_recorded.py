"""Browse a real recording: `emulate` + `record` (real cflib over UDP, real TCP), then the browser
opens it, steps through every frame and saves an edit beside it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from labeling.browse.sources import MISSING_IMAGE_JPEG, RecordingsSource, open_source
from labeling.browse.view import BrowseApp
from labeling.recordings.load import load_acquisition
from schemas.overrides import parse_overrides
from schemas.wire import IMAGE_HEIGHT, IMAGE_WIDTH

DRONET = str(Path(sys.executable).with_name("dronet-collect"))
READY = "emulator ready "


@pytest.mark.slow
def test_browse_a_flight_recorded_from_the_emulator(tmp_path: Path) -> None:
    emulator = subprocess.Popen(
        [DRONET, "emulate", "--radio-port", "0", "--camera-port", "0", "--duration", "30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert emulator.stdout is not None
        line = emulator.stdout.readline()
        assert line.startswith(READY), line
        uris = dict(part.split("=", 1) for part in line[len(READY) :].split())
        record = subprocess.run(
            [
                DRONET,
                "record",
                "--radio",
                uris["radio"],
                "--camera",
                uris["camera"],
                "--out",
                str(tmp_path),
                "--duration",
                "3",
                "--name",
                "flight",
                "--meta",
                "light=dark",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert record.returncode == 0, record.stderr
    finally:
        emulator.terminate()
        emulator.wait(timeout=30)

    source = open_source(tmp_path)
    assert isinstance(source, RecordingsSource)
    (info,) = source.sequences()
    assert info.acquisition_id == "flight" and str(info.characteristics.light) == "dark"
    track = source.track("flight")
    assert len(track) >= 10  # ~3 s at 10 frame/s, minus the first frames before the sync
    assert np.all(np.diff(track.timeline_ns) >= 0)  # plays in arrival order
    matched = track.range_status >= 0
    # Exposure times of matched frames increase; an unmatched frame's estimate may be anything
    # (seen: -32.5 ms for the last frame), which is why playback uses the host clock.
    assert np.all(np.diff(track.t_exposure_ns[matched]) > 0)
    assert track.has_pose and (track.collision >= 0).any()
    # Every frame shows its own image: the byte size /camera/frame recorded for that seq.
    # (Frames received in one recv share a log_time; pairing by log_time alone swaps them.)
    recorded = load_acquisition(tmp_path / "flight.mcap").frames
    no_image = recorded["frame_status"].isin(["truncated", "undecodable"])  # none written
    size_of = dict(
        zip(
            recorded["frame_seq"].tolist(),
            recorded["size_bytes"].mask(no_image, len(MISSING_IMAGE_JPEG)).tolist(),
            strict=True,
        )
    )
    # A frame the recorder could not complete (e.g. the connection began mid-frame) has no
    # image and shows the placeholder.
    shown = [len(source.jpeg("flight", i)) for i in range(len(track))]
    assert shown == [size_of[int(seq)] for seq in track.frame_seq]
    for index in (len(track) // 2, len(track) - 1):
        gray = cv2.imdecode(np.frombuffer(source.jpeg("flight", index), np.uint8), 0)
        assert gray is not None and gray.shape == (IMAGE_HEIGHT, IMAGE_WIDTH)

    viewer = BrowseApp(source, port=0)
    try:
        for _ in range(len(track) - 1):
            viewer.step(+1)
        assert viewer.state.frame_index == len(track) - 1
        viewer.toggle_deleted()
    finally:
        viewer.close()
    sidecar = tmp_path / "flight.overrides.json"
    edits = parse_overrides(sidecar.read_text(), source=str(sidecar))
    assert edits.acquisition_id == "flight"
    assert edits.frames[int(track.frame_seq[-1])].deleted
