"""The flight recorder: a loop's ticks, the station's states and the operator's actions
written to an MCAP file (the robotics log format that Foxglove and rerun read).

MCAP is written with the ``mcap`` library (the format's reference Python writer, pure
Python, small): JSON messages with JSON schemas, LZ4-compressed chunks (``lz4`` is
installed with it; zstd would need another library), an index and statistics so that a
reader finds a topic or a time without reading the whole file. Channels and messages are
:mod:`app.recording.channels`'.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol

from mcap.writer import CompressionType, Writer

from app.bounce.events import BouncerEvent
from app.plant import Fault, PlatformStates, SampleBatch, SetpointHorizon
from app.recording.channels import (
    SCHEMAS,
    Message,
    event_message,
    fault_message,
    sample_messages,
    setpoint_message,
)

PROFILE = "tflex"
"""The MCAP profile of the station's recordings."""


class RecordedTick(Protocol):
    """What the recorder reads of a loop tick (:class:`app.station.loop.LoopTick`)."""

    @property
    def batch(self) -> SampleBatch: ...
    @property
    def states(self) -> PlatformStates: ...
    @property
    def events(self) -> tuple[BouncerEvent, ...]: ...
    @property
    def faults(self) -> tuple[Fault, ...]: ...
    @property
    def plan(self) -> SetpointHorizon | None: ...


def _ns(t: float) -> int:
    return max(0, round(t * 1e9))


class Recorder:
    """One MCAP file being written; channels are registered as first used.

    ``metadata`` (e.g. the scenario and its parameters) goes into the file's ``run``
    metadata record. Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        out: str | Path | IO[bytes],
        metadata: dict[str, str] | None = None,
        compressed: bool = True,
    ):
        self._file: IO[bytes] | None = None
        if isinstance(out, str | Path):
            self._file = open(out, "wb")  # noqa: SIM115 (closed in close())
            stream: IO[bytes] = self._file
        else:
            stream = out
        compression = CompressionType.LZ4 if compressed else CompressionType.NONE
        self._writer = Writer(stream, compression=compression)
        self._writer.start(profile=PROFILE, library="tflex-bounce")
        if metadata:
            self._writer.add_metadata("run", dict(metadata))
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self.messages = 0
        self._closed = False

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            schema = SCHEMAS[topic]
            sid = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def write(self, msg: Message, log_offset: float = 0.0) -> None:
        """One message (topic, time in s, JSON object), logged at its time plus
        ``log_offset`` (the live station's: from the plant's clock to the station's)."""
        topic, t, data = msg
        ns = _ns(t + log_offset)
        self._sequence += 1
        self._writer.add_message(
            self._channel(topic),
            log_time=ns,
            data=json.dumps(data, allow_nan=False).encode(),
            publish_time=ns,
            sequence=self._sequence,
        )
        self.messages += 1

    def tick(self, tick: RecordedTick, log_offset: float = 0.0) -> None:
        """Everything one loop tick saw and did (times: see :meth:`write`)."""
        for msg in sample_messages(tick.batch, tick.states):
            self.write(msg, log_offset)
        if tick.plan is not None:
            self.write(setpoint_message(tick.plan), log_offset)
        for ev in tick.events:
            self.write(event_message(ev), log_offset)
        t_last = float(tick.batch.t[-1]) if len(tick.batch) else 0.0
        for f in tick.faults:
            self.write(fault_message(t_last, f), log_offset)

    def state(self, t: float, **fields: Any) -> None:
        """The station's state (e.g. ``state="bouncing", mode="1d"``) at ``t``."""
        self.write(("/station/state", t, {"t": t, **fields}))

    def action(self, t: float, action: str, **fields: Any) -> None:
        """An operator's action or settings change at ``t``."""
        self.write(("/operator/action", t, {"t": t, "action": action, **fields}))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        if self._file is not None:
            self._file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
