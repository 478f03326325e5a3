"""The live link's fan-out: arrival order, a queued detach, idle turns (no socket opened)."""

from __future__ import annotations

import time

from collector.live import LinkConfig, LinkEvent, LiveLink
from collector.session import LogEvent


class _Collect:
    def __init__(self) -> None:
        self.texts: list[str] = []
        self.idles = 0

    def handle(self, event: LinkEvent) -> None:
        assert isinstance(event, LogEvent)
        self.texts.append(event.text)

    def idle(self) -> None:
        self.idles += 1


def test_a_detach_delivers_everything_queued_before_it_and_nothing_after() -> None:
    link = LiveLink(LinkConfig("udp://127.0.0.1:9", "tcp://127.0.0.1:9"))
    first, second = _Collect(), _Collect()
    link.subscribe(first)
    link.subscribe(second)
    for n in range(300):  # more than one dispatch batch
        link.post("info", f"event {n}")
    link.start()  # the dispatch thread
    link.detach(first)
    link.post("info", "after")
    deadline = time.monotonic() + 30
    while "after" not in second.texts:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    link.close()
    assert first.texts == [f"event {n}" for n in range(300)]
    assert second.texts == [*first.texts, "after"]
    assert first.idles >= 1 and list(link.subscribers) == [second]
