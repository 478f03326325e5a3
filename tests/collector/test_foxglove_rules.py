"""Foxglove's channel rules (``node/foxglove_check.mjs``) on contract files: every schema we
embed parses, every message decodes, no JSON number changes; and the check can fail (a type
list, an integer beyond 2^53)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import Writer

from schemas import topics
from tests.collector.conftest import assert_foxglove_reads_everything, read_as_foxglove
from tests.fixtures.mcap_factory import write_acquisition

# the /sync/match schema of recordings made before: a field typed ["integer", "null"]
OLD_FIELD = {"type": ["integer", "null"], "description": "time of the nearest state sample"}


def _counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with path.open("rb") as stream:
        for _schema, channel, _message in make_reader(stream).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_every_channel_of_a_contract_file_opens_in_foxglove(
    tmp_path: Path, node_reader: list[str]
) -> None:
    acquisition = write_acquisition(tmp_path, "acq", n_frames=20)
    found = read_as_foxglove(node_reader, acquisition.path)
    assert_foxglove_reads_everything(found, _counts(acquisition.path))
    assert set(found) == set(acquisition.topics)
    assert "host_receive_time" in found[topics.CAMERA_FRAME]["fields"]


def test_files_made_before_are_what_foxglove_refused(
    tmp_path: Path, node_reader: list[str]
) -> None:
    legacy = write_acquisition(tmp_path, "old", n_frames=20, legacy_json=True)
    found = read_as_foxglove(node_reader, legacy.path)
    assert found[topics.CAMERA_FRAME]["inexactMessages"] >= 10  # integer ns: rounded in JS
    assert any(" -> " in example for example in found[topics.CAMERA_FRAME]["inexact"])
    path = tmp_path / "nullable.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema: dict[str, Any] = {
            "type": "object",
            "properties": {"frame_seq": {"type": "integer"}, "t_state_ns": OLD_FIELD},
        }
        schema_id = writer.register_schema(
            topics.SCHEMA_SYNC_MATCH, "jsonschema", json.dumps(schema).encode()
        )
        channel = writer.register_channel(topics.SYNC_MATCH, "json", schema_id)
        writer.add_message(channel, 1, b'{"frame_seq":0,"t_state_ns":null}', 1)
        writer.finish()  # type: ignore[no-untyped-call]
    (entry,) = read_as_foxglove(node_reader, path).values()
    assert not entry["parsed"]
    assert entry["error"] == 'Unsupported type ["integer","null"] for t_state_ns'
