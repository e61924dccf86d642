"""Reading a recording back: its messages in time order, its topics and their counts."""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import make_reader


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    t: float  # s, the plant's clock
    data: dict[str, Any]


def messages(
    path: str | Path, topics: Iterable[str] | None = None, start: float | None = None
) -> Iterator[RecordedMessage]:
    """The recording's messages in log-time order, of ``topics`` only if given, from
    ``start`` (s) on if given."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        start_ns = None if start is None else max(0, round(start * 1e9))
        wanted = None if topics is None else list(topics)
        for _schema, channel, msg in reader.iter_messages(
            topics=wanted, starting_at=start_ns, log_time_order=True
        ):
            yield RecordedMessage(channel.topic, msg.log_time / 1e9, json.loads(msg.data))


def topic_counts(path: str | Path) -> dict[str, int]:
    """Messages per topic, from the file's summary statistics."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        return {}
    counts = summary.statistics.channel_message_counts
    return {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}


def metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The file's metadata records by name (e.g. ``run``: the scenario)."""
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
