"""`dronet-collect collect` in headless Chromium against the emulator: live view, Record /
Stop / Keep / Discard, the form, and the labels the page shows against what `build` makes."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader

from schemas import topics
from tests.station.conftest import Page, Station, run_cli, start_emulator, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
# A rule other than the defaults, for the page and for build: the page must follow --config.
CONFIG = """
[collision]
threshold_mm = 1800
[balance]
remove_fraction = 0.0
[augment]
enabled = false
"""
RECORD_S = 20.0


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    with path.open("rb") as stream:
        return {r.name: dict(r.metadata) for r in make_reader(stream).iter_metadata()}


def _frame_seqs(path: Path) -> list[int]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        return [m.sequence for _, _, m in reader.iter_messages(topics=[topics.CAMERA_FRAME])]


def _wait_summary(page: Page, acquisition_id: str) -> None:
    page.page.wait_for_function(
        "id => { const c = document.querySelector('#summary-card');"
        " return c && c.innerText.includes(id) && c.innerText.includes('duration'); }",
        arg=acquisition_id,
        timeout=60_000,
    )


def _series(page: Page, label: str) -> list[Any]:
    (plot,) = [p for p in page.uplots() if p["labels"][0] == label]
    return list(plot["series"][1])


def test_record_keep_discard_and_labels_equal_the_build(
    tmp_path: Path, browser_context: Any
) -> None:
    emulator = start_emulator(tmp_path, "--scenario", "u-turn", "--seed", "3")
    config = tmp_path / "build.toml"
    config.write_text(CONFIG)
    session = tmp_path / "session"
    station = Station(emulator, session, "--config", str(config))
    try:
        page = Page(browser_context, station.url)
        # Live: the image changes and the plots advance.
        first = page.frame_jpeg()
        wait_for(lambda: page.frame_jpeg() not in (b"", first), 120, "a new camera frame")
        assert page.frame_jpeg()[:2] == b"\xff\xd8"
        wait_for(lambda: len(_series(page, "range.front")) > 20, 120, "ToF samples in the plot")
        before = _series(page, "range.front")
        wait_for(lambda: _series(page, "range.front") != before, 60, "the ToF plot to advance")
        tof = _series(page, "range.front")
        (thr,) = {
            v for p in page.uplots() if p["labels"][0] == "range.front" for v in p["series"][2]
        }
        assert thr == 1800.0 and all(0 <= v <= 4000 for v in tof)

        # Acquisition 1: indoor, turns, pilot "ada".
        page.choose("path", "turns")
        page.type_into("pilot", "ada")
        page.type_into("notes", "first")
        page.click("● Record")
        page.wait_text("REC acq-001")
        time.sleep(RECORD_S)
        page.click("■ Stop")
        _wait_summary(page, "acq-001")
        # The acquisition's labels as the page plots them, by frame (NaN: dropped by build).
        (labels,) = [p for p in page.uplots() if p["labels"][0] == "collision"]
        shown = {
            int(seq): (collision, yaw)
            for seq, collision, yaw in zip(*labels["series"], strict=True)
            if collision is not None and collision == collision
        }
        card = page.page.locator("#summary-card").inner_text()
        assert "acq-001" in card and "matched" in card and "collision" in card
        page.click("Keep")
        page.wait_text("— kept")
        # The form is remembered; change two fields for acquisition 2.
        assert page.value("pilot") == "ada"
        page.choose("light", "dark")
        page.type_into("notes", "second")
        page.click("● Record")
        page.wait_text("REC acq-002")
        time.sleep(5.0)
        page.click("■ Stop")
        _wait_summary(page, "acq-002")
        page.click("Discard (moves to discarded/)")
        page.wait_text("— discarded")
        assert page.external_requests() == []
        page.page.close()
    finally:
        station.stop()
        emulator.stop()

    # The folder: exactly the kept MCAP, the discarded one under discarded/.
    assert sorted(p.name for p in session.iterdir()) == ["acq-001.mcap", "discarded"]
    assert sorted(p.name for p in (session / "discarded").iterdir()) == ["acq-002.mcap"]
    kept = _metadata(session / "acq-001.mcap")["acquisition"]
    dropped = _metadata(session / "discarded" / "acq-002.mcap")["acquisition"]
    assert (kept["path"], kept["pilot"], kept["notes"], kept["light"]) == (
        "turns",
        "ada",
        "first",
        "normal",
    )
    assert (dropped["path"], dropped["pilot"], dropped["notes"], dropped["light"]) == (
        "turns",
        "ada",
        "second",
        "dark",
    )
    seqs = _frame_seqs(session / "acq-001.mcap")
    assert len(seqs) >= 50 and seqs == sorted(seqs)

    # build labels == what the page showed, for the same frames.
    dataset = tmp_path / "dataset"
    built = run_cli(
        ["build", str(session), "--out", str(dataset), "--config", str(config), "--no-progress"]
    )
    assert built.returncode == 0, built.stderr
    table = pq.read_table(dataset / "data").to_pandas()
    rows = {int(r.frame_seq): (int(r.collision), float(r.yaw_rate)) for r in table.itertuples()}
    assert len(rows) >= 50 and set(shown) == set(rows), (len(shown), len(rows))
    for seq, (collision, yaw) in shown.items():
        assert int(collision) == rows[seq][0], seq
        assert abs(float(yaw) - rows[seq][1]) <= 1e-6, seq  # float32 on the wire
