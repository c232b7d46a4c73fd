"""A capture as Foxglove channels: written to MCAP (`export --mcap`, `record --mcap`) or served live.

`Channels` turns one pass of the pipeline into messages, one JSON object each:

| topic | schema | one message per |
|---|---|---|
| `/bus/raw` | servoshark.RawChunk | chunk as read (`t_ns`, base64 `data`, `channel`, `start`), for `sources.mcap` |
| `/bus/frames` | servoshark.Record | frame or junk run: its JSON-lines object (README "JSON lines") |
| `/servo/<id>/state` | servoshark.ServoState | response of the servo: its state after it, in units (deg, V, A, W, °C) |
| `/bus/findings` | foxglove.Log | finding: level from severity, name the rule id, file:line the capture and frame |
| `/bus/stats` | servoshark.BusStats | second of capture time: frames/s, errors/s, bus load % |

log_time is the record's first byte in ns since the epoch; in a capture without
times it is the record number (the metadata record says which), and there is
no `/bus/stats`. `McapSink` writes zstd chunks with CRCs, statistics and
indexes; each chunk goes to the OS when it is full (and, live, at least every
second), so a killed writer loses at most the chunk it had open.
"""
from __future__ import annotations

import base64
import json
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, BinaryIO

from analyzer import __version__
from analyzer.model import RESPONSE, Chunk, Decoded, Event, Junk, Tick
from analyzer.output.records import record
from analyzer.state import BusState, Servo
from dissectors.fields import FIELDS
from dissectors.units import STATUS_BITS

if TYPE_CHECKING:
    from analyzer.options import Options
    from analyzer.pipeline import Chain

RAW, FRAMES, FINDINGS, STATS = "/bus/raw", "/bus/frames", "/bus/findings", "/bus/stats"
METADATA = "servoshark"  # the name of the metadata record
NS = 1_000_000_000
LIVE_FLUSH_NS = NS  # live, the open chunk goes to the disk at least this often
LOG_LEVELS = {"info": 2, "warning": 3, "error": 4}  # foxglove.LogLevel: 1 DEBUG .. 5 FATAL

_NUMBER = {"type": ["number", "null"]}
_INT = {"type": ["integer", "null"]}


def _schema(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, "type": "object", "properties": properties}


_JSON_TYPES = {int: "integer", float: "number", bool: "boolean", str: "string", list: "array"}


def _field_schemas() -> tuple[dict[str, Any], dict[str, Any]]:
    """The `fields` and `units` of a record, each described from the field table (dissectors/fields.py):
    the same names, titles, units and named values as the text view, the filters and the Lua dissector."""
    fields: dict[str, Any] = {}
    units: dict[str, Any] = {}
    for f in FIELDS.values():
        text = f.title + (f" ({f.unit})" if f.unit else "") + (f": {f.description}" if f.description else "")
        fields[f.name] = {"description": text}
        if f.type != "none":  # a container (sync records): its items are records of other fields
            fields[f.name]["type"] = "string" if f.type == "bytes" else "integer"  # bytes are lowercase hex
        if f.values:
            fields[f.name]["description"] += "; " + ", ".join(f"{k} {v}" for k, v in sorted(f.values.items()))
        for key, typ in f.unit_keys().items():
            units[key] = {"type": [_JSON_TYPES[typ], "null"], "description": f"{f.title}" + (
                f", in {f.quantity.symbol}" if f.quantity is not None and key == f.unit_key else "")}
    return fields, units


_FIELDS, _UNITS = _field_schemas()

RAW_SCHEMA = _schema("servoshark.RawChunk", "Bytes as one serial read (or a capture file's block) delivered them", {
    "t_ns": {**_INT, "description": "time of the last byte (of the first with start), ns since the epoch"},
    "data": {"type": "string", "contentEncoding": "base64"},
    "channel": {"type": "integer", "description": "0 the shared wire; 1, 2 the lines of a tap"},
    "start": {"type": "boolean", "description": "t_ns is the first byte's time, not the last's"},
    "prev_ns": {**_INT, "description": "a serial read's look before it, ns: its first byte came after "
                "prev_ns - latency_ns (absent from a sample clock)"},
    "latency_ns": {"type": "integer", "description": "what the adapter may hold bytes back, ns"},
    "bounds": {"type": "array", "items": {"type": "integer"}, "description": "a frame's own times and their "
               "bounds, ns: t, t_lo, t_hi, t_end, t_end_lo, t_end_hi, gap, gap_lo, gap_hi"},
})
RECORD_SCHEMA = _schema("servoshark.Record", "A frame or junk run, as servoshark decode --format jsonl prints it", {
    "type": {"enum": ["frame", "junk"]}, "n": {"type": "integer"}, "t": _NUMBER, "t_end": _NUMBER,
    "channel": {"type": "integer"}, "dir": {"enum": ["command", "response"]}, "cmd_id": _INT,
    "cmd": {"type": "string"}, "servo": _INT, "length": _INT, "raw": {"type": "string"},
    "checksum_ok": {"type": ["boolean", "null"]}, "truncated": {"type": "boolean"},
    "malformed": {"type": ["string", "null"]}, "documented": {"type": "boolean"},
    "fields": {"type": "object", "description": "wire integers under the document's field names",
               "properties": _FIELDS},
    "units": {"type": "object", "description": "engineering units beside them", "properties": _UNITS},
    "request_in": _INT, "response_in": {"type": ["array", "null"], "items": {"type": "integer"}},
    "latency_s": _NUMBER, "reason": {"type": "string"},
    "findings": {"type": "array", "items": {"type": "string"}},
})
STATE_SCHEMA = _schema("servoshark.ServoState", "What the traffic has shown of one servo, after a response of it", {
    "servo_id": {"type": "integer"}, "frame": {"type": "integer", "description": "the response that told it"},
    "online": {"type": ["boolean", "null"]}, "position_deg": _NUMBER, "turns": _INT, "voltage_v": _NUMBER,
    "current_a": _NUMBER, "power_w": _NUMBER, "temperature_c": _NUMBER,
    "status": {"type": "integer", "description": "status bits (appendix A), 0 until a status was read: " + ", ".join(
        f"{1 << b} {name}" for b, name in enumerate(STATUS_BITS))},
    "status_flags": {"type": "array", "items": {"enum": list(STATUS_BITS)}},
    "motion": {"type": ["string", "null"], "enum": ["released", "holding", "damping", None]},
})
STATS_SCHEMA = _schema("servoshark.BusStats", "One second of capture time", {
    "window_s": {"type": "number"}, "frames": {"type": "integer"}, "errors": {"type": "integer"},
    "frames_per_s": {"type": "number"}, "errors_per_s": {"type": "number"}, "bytes": {"type": "integer"},
    "bus_load_pct": {"type": "number", "description": "bytes x 10 bits / (window x baud)"},
})
# The well-known schema, as Foxglove defines it, so its Log panel shows the findings.
LOG_SCHEMA = {
    "title": "foxglove.Log", "description": "A log message", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time", "description": "Timestamp of log message",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
        "level": {"title": "foxglove.LogLevel", "description": "Log level",
                  "oneOf": [{"title": t, "const": i} for i, t in
                            enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}


def schema_of(topic: str) -> dict[str, Any]:
    if topic.startswith("/servo/"):
        return STATE_SCHEMA
    return {RAW: RAW_SCHEMA, FRAMES: RECORD_SCHEMA, FINDINGS: LOG_SCHEMA, STATS: STATS_SCHEMA}[topic]


def servo_topic(servo_id: int) -> str:
    return f"/servo/{servo_id}/state"


def metadata(source: str, fmt: str, timing: str, baud: int) -> dict[str, str]:
    """The MCAP metadata record: what the capture was and what log_time means in it."""
    timed = timing != "none"
    return {
        "source": source, "format": fmt, "timing": timing, "baud": str(baud),
        "log_time": "ns since the Unix epoch: a record's first byte" if timed
        else "record number: the capture has no times",
        "servoshark_version": __version__,
    }


Message = tuple[str, int, dict[str, Any]]  # topic, log_time, the JSON object
Publish = Callable[[str, int, dict[str, Any]], None]  # where a message goes: a file, a server
_encode = json.JSONEncoder(separators=(",", ":")).encode  # one encoder: json.dumps builds one per call


class Channels:
    """The messages of every channel, from one pass of `pipeline.Chain`."""

    def __init__(self, source: str, timed: bool, options: Options) -> None:
        self.source = source
        self.timed = timed
        self.options = options  # its baud follows the bus's: bus load is measured at the rate of the moment
        self._last_ns = 0  # a record without time in a timed capture gets the time before it
        self._end_ns = 0  # of the last byte so far: where the last second of /bus/stats ends
        self._reads = 0
        self._window: _Window | None = None

    def _time(self, t_ns: int | None, n: int) -> int:
        if not self.timed:
            return n
        if t_ns is not None:
            self._last_ns = t_ns
        return self._last_ns

    def chunk(self, chunk: Chunk) -> Message:
        self._reads += 1
        message: dict[str, Any] = {"t_ns": chunk.t_ns, "data": base64.b64encode(chunk.data).decode("ascii"),
                                   "channel": chunk.channel, "start": chunk.start}
        if chunk.prev_ns is not None:
            message["prev_ns"], message["latency_ns"] = chunk.prev_ns, chunk.latency_ns
        if chunk.bounds is not None:
            message["bounds"] = list(chunk.bounds)
        return RAW, self._time(chunk.t_ns, self._reads), message

    def item(self, item: Decoded | Junk | Tick | None, state: BusState) -> list[Message]:
        """What a record, just analysed, tells: servo states and the seconds it closed."""
        out: list[Message] = []
        if item is None:
            if self._window is not None:
                out.append(self._window.message(self._end_ns, final=True))
            return out
        t_ns: int | None
        t_end: int | None
        if isinstance(item, Tick):
            t_ns = t_end = item.t_ns
        else:
            rec = item if isinstance(item, Junk) else item.frame
            t_ns, t_end = rec.t_ns, rec.t_end_ns
        if t_end is not None and t_end > self._end_ns:
            self._end_ns = t_end
        if self.timed and t_ns is not None:
            out.extend(self._seconds(t_ns))
        if isinstance(item, Tick):
            return out
        if isinstance(item, Junk):
            if self._window is not None:
                self._window.add(len(item.raw), frame=False, error=True)
            return out
        f = item.frame
        if self._window is not None:
            self._window.add(len(f.raw), frame=True, error=f.checksum_ok is not True)
        # A response is what tells of a servo: a command only says what it was asked.
        if (f.kind == RESPONSE and f.checksum_ok is True and item.servo is not None
                and (s := state.servos.get(item.servo)) is not None):
            out.append((servo_topic(s.servo_id), self._time(f.t_ns, f.n), _state(s, f.n)))
        return out

    def event(self, ev: Event) -> list[Message]:
        """A record, complete with pairing and findings: its JSON-lines object and a log line per finding."""
        item = ev.item
        t = self._time(item.t_ns if isinstance(item, Junk) else item.frame.t_ns, ev.n)
        rec = record(ev)
        out: list[Message] = [(FRAMES, t, rec)]
        for x in ev.findings:
            out.append((FINDINGS, t, {
                "timestamp": {"sec": t // NS, "nsec": t % NS}, "level": LOG_LEVELS.get(x.severity, 0),
                "message": x.message, "name": x.rule, "file": self.source, "line": x.frames[0]}))
        return out

    def _seconds(self, t_ns: int) -> Iterator[Message]:
        w = self._window
        if w is None:
            self._window = _Window(t_ns, self.options.char_ns)
            return
        if t_ns < w.start + NS:
            return
        yield w.message(w.start + NS)
        quiet = (t_ns - w.start) // NS  # whole seconds since this window began
        if quiet > 1:  # a silence: one second of nothing marks it, then the second t_ns is in
            yield _Window(w.start + NS, self.options.char_ns).message(w.start + 2 * NS)
        self._window = _Window(w.start + quiet * NS, self.options.char_ns)


class _Window:
    """One second of capture time: what went on the wire in it."""

    def __init__(self, start: int, char_ns: int):
        self.start, self.char_ns = start, char_ns
        self.frames = self.errors = self.bytes = 0

    def add(self, nbytes: int, frame: bool, error: bool) -> None:
        """A frame, or a junk run (an error, as a frame with a bad or no checksum is)."""
        self.frames += frame
        self.errors += error
        self.bytes += nbytes

    def message(self, end: int, final: bool = False) -> Message:
        span = max(end - self.start, 1) if final else NS
        s = span / NS
        return STATS, self.start + span, {
            "window_s": s, "frames": self.frames, "errors": self.errors,
            "frames_per_s": self.frames / s, "errors_per_s": self.errors / s, "bytes": self.bytes,
            "bus_load_pct": 100 * self.bytes * self.char_ns / span}


def _state(s: Servo, n: int) -> dict[str, Any]:
    return {
        "servo_id": s.servo_id, "frame": n, "online": s.online, "position_deg": s.position_deg,
        "turns": s.turns, "voltage_v": s.voltage_v,
        "current_a": None if s.current_ma is None else s.current_ma / 1000,
        "power_w": None if s.power_mw is None else s.power_mw / 1000,
        "temperature_c": s.temperature_c,
        "status": sum(1 << STATUS_BITS.index(name) for name in s.status_flags),
        "status_flags": list(s.status_flags), "motion": s.motion,
    }


def run(chain: Chain, sinks: list[Publish]) -> Iterator[Event]:
    """One pass of `chain`, every message to every sink; yields the events, for progress."""
    capture = chain.capture
    channels = Channels(capture.name, capture.timing != "none", chain.options)
    chunks = capture.chunks

    def tee() -> Iterator[Chunk]:
        for chunk in chunks:
            if chunk.data:  # an empty chunk is an idle port's time passing: no bytes to keep
                _send(sinks, channels.chunk(chunk))
            yield chunk

    capture.chunks = tee()
    for item, events in chain.records():
        for m in channels.item(item, chain.analyzer.state):
            _send(sinks, m)
        for ev in events:
            for m in channels.event(ev):
                _send(sinks, m)
            yield ev


def _send(sinks: list[Publish], message: Message) -> None:
    for sink in sinks:
        sink(*message)


class McapSink:
    """Messages to an MCAP file: one channel per topic, registered as it first appears."""

    CHUNK_SIZE = 1024 * 1024

    def __init__(self, stream: BinaryIO, meta: dict[str, str], flush_ns: int | None = None,
                 clock: Callable[[], int] | None = None):
        from mcap.writer import CompressionType, IndexType, Writer  # export --pcapng alone runs without it

        self._out = _Through(stream)
        self._writer = Writer(self._out,  # type: ignore[arg-type]  # it only writes and tells, as _Through does
                              chunk_size=self.CHUNK_SIZE, compression=CompressionType.ZSTD,
                              index_types=IndexType.ALL, use_statistics=True, use_summary_offsets=True)
        self._writer.start(profile="", library=f"servoshark {__version__}")
        self._writer.add_metadata(METADATA, meta)
        self._out.through()  # header and metadata in one write: a pipe's reader sniffs both at once
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence = 0
        self._flush_ns, self._clock = flush_ns or 0, clock or (lambda: 0)
        self._next_flush = clock() + flush_ns if clock and flush_ns else None  # None: no flush until close

    def __call__(self, topic: str, log_time: int, message: dict[str, Any]) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self._channel(topic)
        self._sequence += 1
        self._writer.add_message(channel, log_time=log_time, publish_time=log_time, sequence=self._sequence,
                                 data=_encode(message).encode())
        if self._next_flush is not None and (now := self._clock()) >= self._next_flush:
            self._writer.flush()  # the open chunk too: live, a kill loses at most a second
            self._next_flush = now + self._flush_ns

    def _channel(self, topic: str) -> int:
        schema = schema_of(topic)
        sid = self._schemas.get(schema["title"])
        if sid is None:
            sid = self._schemas[schema["title"]] = self._writer.register_schema(
                schema["title"], "jsonschema", json.dumps(schema).encode())
        return self._writer.register_channel(topic, "json", sid)

    def close(self) -> None:
        """The last chunk, the summary (statistics, indexes) and the footer."""
        self._writer.finish()
        self._out.flush()


class _Through:
    """The stream under the MCAP writer: each write (a whole chunk and its indexes) goes out at once,
    and the position is counted here, since a pipe cannot tell it."""

    def __init__(self, stream: BinaryIO):
        self._stream = stream
        self._pos = 0
        self._through = False

    def through(self) -> None:
        self._through = True
        self._stream.flush()

    def write(self, data: bytes) -> int:
        self._stream.write(data)
        self._pos += len(data)
        if self._through:
            self._stream.flush()
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        self._stream.flush()
