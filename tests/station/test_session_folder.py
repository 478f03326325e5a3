"""The session folder: ids go on across restarts, discard moves (never deletes), the form
starts from the newest acquisition's characteristics."""

from __future__ import annotations

import time
from pathlib import Path

from collector.mcap_sink import McapSink, PartFile
from dronet_collect.station.session import SessionFolder, Status, acquisition_id, describe
from schemas import topics
from schemas.acquisition import Characteristics, Light


def _write(path: Path, characteristics: Characteristics) -> None:
    part = PartFile(path)
    sink = McapSink(part.stream, clock_ns=time.monotonic_ns)
    sink.add_metadata(topics.META_ACQUISITION, characteristics.to_metadata())
    sink.finish()
    part.commit()


def test_numbering_goes_on_and_discard_moves_the_file(tmp_path: Path) -> None:
    folder = SessionFolder(tmp_path / "s")
    folder.create()
    assert folder.next_number() == 1 and acquisition_id(1) == "acq-001"
    _write(folder.path_of("acq-001"), Characteristics(pilot="ada"))
    _write(folder.path_of("acq-002"), Characteristics(pilot="bo", light=Light.DARK))
    (folder.root / "acq-003.mcap.part").write_bytes(b"\x89MCAP0\r\n")  # a crashed one
    (folder.root / "notes.txt").write_text("not ours")
    assert folder.discard("acq-002") == folder.root / "discarded" / "acq-002.mcap"
    assert not folder.path_of("acq-002").exists()
    again = SessionFolder(tmp_path / "s")
    assert [(e.acquisition_id, e.status) for e in again.entries()] == [
        ("acq-001", Status.KEPT),
        ("acq-002", Status.DISCARDED),
        ("acq-003", Status.INTERRUPTED),
    ]
    assert again.next_number() == 4
    remembered = again.last_characteristics()
    assert remembered is not None and remembered.pilot == "bo" and remembered.light is Light.DARK
    assert "pilot bo" in describe(remembered)
    again.restore("acq-002")
    assert folder.path_of("acq-002").exists()
