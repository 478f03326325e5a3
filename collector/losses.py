"""Pure. What a salvaged recording lost, per topic, judged on its own records (sequence gaps, frames
without images, indexes after a bad chunk, the tail after the last kept message)."""

from __future__ import annotations

import bisect
import json
from dataclasses import dataclass, field

from schemas import topics

# statuses the recorder writes an image for (collector/recorder.py: not undecodable, truncated)
IMAGE_STATUSES = frozenset({"ok", "duplicate_tick"})


@dataclass(frozen=True, slots=True)
class TopicLoss:
    """One topic: what is kept, what the file proves lost inside it, where its tail begins."""

    topic: str
    kept: int
    lost: int  # sequence gaps, damaged chunks' messages, images of kept frames
    lost_first_ns: int | None  # log-time range of those (None: nothing lost)
    lost_last_ns: int | None
    last_kept_ns: int | None  # after this log time a cut file lost the topic's messages
    lost_seq: tuple[int, ...] = ()  # the lost sequence numbers, where known

    def line(self, cut: bool, origin_ns: int) -> str:
        """``/camera/image: kept 281, lost 6 (seq 270..275, 27.012..27.515 s)``."""

        def at(ns: int) -> str:
            return f"{(ns - origin_ns) / 1e9:.3f}"

        text = f"{self.topic}: kept {self.kept}, lost {self.lost}"
        if self.lost and self.lost_first_ns is not None and self.lost_last_ns is not None:
            seq = f"seq {self.lost_seq[0]}..{self.lost_seq[-1]}, " if self.lost_seq else ""
            text += f" ({seq}{at(self.lost_first_ns)}..{at(self.lost_last_ns)} s)"
        if cut:
            tail = "-" if self.last_kept_ns is None else at(self.last_kept_ns)
            text += f"; and whatever was logged after {tail} s"
        return text


@dataclass(slots=True)
class _Channel:
    topic: str
    messages: int = 0
    sequences: dict[int, int] = field(default_factory=dict)  # sequence -> log time
    index_lost: list[int] = field(default_factory=list)  # log times from damaged chunks' indexes
    last_ns: int | None = None


class LossLedger:
    """Fed with every kept message and every damaged chunk's message index, in file order."""

    def __init__(self) -> None:
        self._channels: dict[str, _Channel] = {}
        self._frames: dict[int, tuple[int, str]] = {}  # /camera/frame seq -> (log time, status)

    def kept(self, topic: str, sequence: int, log_time_ns: int, data: bytes) -> None:
        ch = self._channels.setdefault(topic, _Channel(topic))
        ch.messages += 1
        ch.sequences[sequence] = log_time_ns
        ch.last_ns = log_time_ns if ch.last_ns is None else max(ch.last_ns, log_time_ns)
        if topic == topics.CAMERA_FRAME:
            try:
                status = str(json.loads(data).get("status", "ok"))
            except (ValueError, AttributeError):
                status = "?"
            self._frames[sequence] = (log_time_ns, status)

    def lost_index(self, topic: str, log_times_ns: list[int]) -> None:
        """The message index of a chunk that was dropped: its messages on ``topic``."""
        self._channels.setdefault(topic, _Channel(topic)).index_lost.extend(log_times_ns)

    def report(self) -> list[TopicLoss]:
        return [self._topic(ch) for _, ch in sorted(self._channels.items())]

    def _topic(self, ch: _Channel) -> TopicLoss:
        if ch.topic == topics.CAMERA_IMAGE and self._frames:
            expected = {s for s, (_, status) in self._frames.items() if status in IMAGE_STATUSES}
            missing = sorted(expected - set(ch.sequences))
            times = [self._frames[s][0] for s in missing]
            return _loss(ch, missing, times, len(missing))
        if ch.messages > 1 and len(ch.sequences) == ch.messages and min(ch.sequences) >= 0:
            # a counter from 0 (the recorder's per channel, the frame seq): gaps are lost
            seqs = sorted(ch.sequences)
            present = set(seqs)
            missing = [s for s in range(seqs[-1]) if s not in present]
            times = list(ch.index_lost)
            for s in missing:  # bounded by the kept neighbours
                after = bisect.bisect_right(seqs, s)
                times.append(ch.sequences[seqs[after]])
                if after > 0:
                    times.append(ch.sequences[seqs[after - 1]])
            return _loss(ch, missing, times, len(missing))
        return _loss(ch, [], ch.index_lost, len(ch.index_lost))


def _loss(ch: _Channel, seqs: list[int], times: list[int], lost: int) -> TopicLoss:
    return TopicLoss(
        topic=ch.topic,
        kept=ch.messages,
        lost=lost,
        lost_first_ns=min(times) if lost and times else None,
        lost_last_ns=max(times) if lost and times else None,
        last_kept_ns=ch.last_ns,
        lost_seq=tuple(seqs),
    )
