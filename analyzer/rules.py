"""The rule catalog (DESIGN "Rules"): one registry, each rule a small function.

A rule has a dotted id (a public contract: users switch rules off by id, CI
greps them), a severity, the document section it enforces and a description.
Its check looks at the facts of one record and returns nothing, a message, or
(frames, message) pairs; findings are data, never prints or exceptions.
"""
from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar, cast

from dissectors import REGISTRY, Cmd, DataId
from dissectors.envelope import BROADCAST, EXTENDED, EXTENDED_HEAD, HEAD, OVERHEAD, checksum
from dissectors.syncasync import SYNC_LENGTHS
from dissectors.units import BAUD_CODES, DATA_IDS, STATUS_BITS, STOP_MODES

from .bounds import Undecided, ms, straddled
from .model import CAPTURE_END, CAPTURE_START, EDGE_JUNK, Decoded, Event, Frame, Junk, earliest, end_bounds, latest
from .options import Options
from .pairing import END, Expectation, owed
from .state import MOVES, RELEASED, BusState

# What a rule looks at: frames that are not clean (a bad checksum, malformed, unknown or
# undocumented, a pause inside; clean frames, the bulk of a capture, skip these rules),
# commands, responses, frames cut short (only these rules: no meaning is read into them),
# junk, or expectations closed unanswered.
FRAME, COMMAND, RESPONSE, TRUNCATED, JUNK, UNANSWERED = (
    "frame", "command", "response", "truncated", "junk", "unanswered")
# What a rule on commands and responses needs to have anything to say (its prefilter, any one of
# these): the analysis sets these signals per record from pairing and timing, and a rule whose
# signals are all unset is not called. Most frames of a healthy bus raise none.
SIGNALS = ("fast", "slow", "late", "unpaired", "collided", "ahead", "broadcast", "sync", "armed")
FAST, SLOW, LATE, UNPAIRED, COLLIDED, AHEAD, TO_BROADCAST, IS_SYNC, ARMED = (1 << i for i in range(len(SIGNALS)))


@dataclass(slots=True)
class Facts:
    """What is known when a record is looked at. `state` is as it was before this record."""

    event: Event | None
    state: BusState
    options: Options
    d: Decoded | None = None
    junk: Junk | None = None
    timed: bool = False  # the capture has times
    quality: str = "none"  # how good they are: exact, estimated, none
    prev_command: Frame | None = None  # the previous command's frame
    interval_ns: int | None = None
    paired: Expectation | None = None
    meanwhile: Event | None = None  # a command sent after the one this response answers
    ahead: list[Expectation] | tuple[()] = ()  # later records of this answer's sync group, answered before it
    collided: list[Expectation] | tuple[()] = ()  # on a command: answers its servos still owed when it was sent
    unanswered: list[Expectation] = field(default_factory=list)
    commands_seen: int = 0  # commands so far, this one included
    start_ns: int | None = None  # the capture's first byte
    end_ns: int | None = None  # its last byte so far
    undecided: dict[str, Undecided] = field(default_factory=dict)  # the timing cases bounds left undecided

    @property
    def n(self) -> int:
        assert self.event is not None  # set before any rule looks
        return self.event.n


if TYPE_CHECKING:
    # What a rule sees, by what it looks at (its `on`): the analysis fills the one Facts so.
    class FrameFacts(Facts):
        """On frames, commands, responses, frames cut short and unanswered commands: `d` is the frame."""

        event: Event
        d: Decoded
        junk: None

    class JunkFacts(Facts):
        """On junk: `junk` is the bytes."""

        event: Event
        d: None
        junk: Junk


# What a check returns: nothing, a message on its record, (frames, message), or a list of either.
Pair = tuple[tuple[int, ...], str]
Result = str | Pair | Sequence[str | Pair] | None
F = TypeVar("F", bound=Facts)


@dataclass(frozen=True)
class Rule:
    id: str
    severity: str
    section: str
    description: str
    on: frozenset[str]
    cmds: frozenset[int] | None
    check: Callable[[Facts], Result]
    needs_time: bool = False  # looks only at times: silent on a capture without them
    needs: int = 0  # on commands and responses: called only when one of these SIGNALS is set (0: always)
    # (field, mask): has something to say only of a frame whose field has one of these bits set, so
    # that a frame with none is plain to it (lane.py takes such frames in bulk)
    bits: tuple[str, int] | None = None


RULES: dict[str, Rule] = {}


def rule(id: str, severity: str, section: str, description: str, on: str | tuple[str, ...] = FRAME,
         cmds: Collection[int] | None = None, needs_time: bool = False, needs: tuple[str, ...] = (),
         bits: tuple[str, int] | None = None) -> Callable[[Callable[[F], Result]], Callable[[F], Result]]:
    def register(check: Callable[[F], Result]) -> Callable[[F], Result]:
        ons = frozenset((on,) if isinstance(on, str) else on)
        mask = 0
        for signal in needs:
            mask |= 1 << SIGNALS.index(signal)
        # The analysis gives each rule the Facts its `on` promises (FrameFacts, JunkFacts).
        RULES[id] = Rule(id, severity, section, description, ons, None if cmds is None else frozenset(cmds),
                         cast("Callable[[Facts], Result]", check), needs_time, mask, bits)
        return check

    return register


SINGLE_TURN = (Cmd.SINGLE_TURN_BASIC, Cmd.SINGLE_TURN_TIME, Cmd.SINGLE_TURN_SPEED)
MULTI_TURN = (Cmd.MULTI_TURN_BASIC, Cmd.MULTI_TURN_TIME, Cmd.MULTI_TURN_SPEED)
WITH_ACCEL = (Cmd.SINGLE_TURN_TIME, Cmd.SINGLE_TURN_SPEED, Cmd.MULTI_TURN_TIME, Cmd.MULTI_TURN_SPEED)
# Commands that may address 0xFF, "all online servos" (sections 6.2-8.2, 10.2-12.2).
BROADCAST_OK = MOVES
# Responses with a result byte (section 6.3), from the registry.
OPTIONAL_ACK = tuple(sorted(
    cmd for (kind, cmd), spec in REGISTRY.items()
    if kind == "response" and "result" in (getattr(sc, "name", None) for sc in getattr(spec.struct, "subcons", ()))))


def _records(d: Decoded, cmds: Collection[int]) -> list[tuple[str, dict[str, Any]]]:
    """(where, fields) of each move in a frame: itself, or each record of a sync command."""
    if d.frame.cmd_id == Cmd.SYNC:
        if d.fields.get("cmd") not in cmds:
            return []
        return [(f"record {i + 1} (servo {r.get('servo_id')})", r)
                for i, r in enumerate(d.fields.get("records", ())) if isinstance(r, dict)]
    return [("", d.fields)] if d.frame.cmd_id in cmds else []


def _inner(d: Decoded) -> int | None:
    return d.fields.get("cmd") if d.frame.cmd_id == Cmd.SYNC else d.frame.cmd_id


def _at(where: str) -> str:
    return f"{where}: " if where else ""


def before_capture(x: FrameFacts) -> bool:
    """Is this response, which answers nothing, in the capture's first timeout with no command
    before it? Then it answers one sent before the capture started."""
    if x.commands_seen:
        return False
    t, start = x.d.frame.t_ns, x.start_ns
    return t is None or start is None or t - start <= x.options.timeout_ns


def ended_early(x: Facts, e: Expectation) -> bool:
    """Did the capture end before `e`'s answer was due: within its timeout, or (without
    times) with no command after it?"""
    if e.closed_by != END:
        return False
    if e.deadline_ns is not None:
        return x.end_ns is None or e.deadline_ns > x.end_ns
    return e.seq == x.commands_seen


# -- frames ---------------------------------------------------------------
@rule("frame.checksum", "error", "3.1", "checksum mismatch")
def _checksum(x: FrameFacts) -> Result:
    f = x.d.frame
    if f.checksum_ok is False:
        answers = "" if x.paired is None else f": the answer to frame {x.paired.command.n} came damaged"
        return f"checksum 0x{f.raw[-1]:02x}, the bytes sum to 0x{checksum(f.raw[:-1]):02x}{answers}"
    return None


@rule("frame.length", "error", "3.1", "length byte not allowed for this cmd_id")
def _length(x: FrameFacts) -> Result:
    f, spec = x.d.frame, x.d.spec
    if spec is not None and spec.lengths is not None and f.length is not None and not f.truncated \
            and f.length not in spec.lengths:
        allowed = ", ".join(map(str, sorted(spec.lengths)))
        return f"{spec.name} {f.kind} has length {f.length}; section {spec.section} allows {allowed}"
    return None


@rule("frame.unknown_command", "warning", "2", "cmd_id not in the document")
def _unknown(x: FrameFacts) -> Result:
    if x.d.name == "unknown" and x.d.frame.cmd_id is not None:
        return f"cmd_id 0x{x.d.frame.cmd_id:02x} is not a command of the document or the vendor SDKs"
    return None


@rule("frame.undocumented_command", "info", "ERRATA: Beyond the document", "cmd_id known from vendor SDKs only")
def _undocumented(x: FrameFacts) -> Result:
    if not x.d.documented and x.d.name != "unknown":
        return f"{x.d.name} (0x{x.d.frame.cmd_id:02x}) is known only from the vendor SDKs"
    return None


def _cut(f: Frame) -> str:
    extended = EXTENDED_HEAD - HEAD if len(f.raw) > 5 and f.raw[3] == EXTENDED else 0
    need = "" if f.length is None else f" of {f.length + OVERHEAD + extended}"
    return f"only {len(f.raw)}{need} bytes"


@rule("frame.truncated", "error", "3", "a new frame starts inside a frame", on=TRUNCATED)
def _truncated(x: FrameFacts) -> Result:
    f = x.d.frame
    if not f.at_end:
        return f"{_cut(f)} before the next frame started"
    return None


@rule("bus.junk", "warning", "1.1", "bytes outside any frame (noise, wrong baud, collision)", on=JUNK)
def _junk(x: JunkFacts) -> Result:
    j = x.junk
    if j.reason not in EDGE_JUNK:
        return f"{_bytes(len(j.raw))} outside any frame ({j.reason})"
    return None


def _bytes(n: int) -> str:
    return f"{n} byte{'s' if n != 1 else ''}"


@rule("capture.edge", "info", "-", "the capture starts or ends inside the traffic (not the bus's fault)",
      on=(TRUNCATED, JUNK, RESPONSE, UNANSWERED), needs=("unpaired",))
def _edge(x: FrameFacts | JunkFacts) -> Result:
    # What a ring-buffer file or a timed capture of a healthy bus shows at its edges: not the bus's fault.
    if x.junk is not None:
        if x.junk.reason == CAPTURE_START:
            return f"{_bytes(len(x.junk.raw))} before the first frame: the capture started inside a frame"
        if x.junk.reason == CAPTURE_END:
            return f"a header's first byte (0x{x.junk.raw[0]:02x}), and the capture ended"
        return None
    f = x.d.frame
    if x.unanswered:
        e = x.unanswered[0]
        if ended_early(x, e) and owed(x.state, e):
            if e.deadline_ns is None or x.end_ns is None or f.t_end_ns is None:
                return f"the capture ended before servo {e.servo}'s {e.name} answer"
            return (f"the capture ended {(x.end_ns - f.t_end_ns) / 1e6:.3f} ms after this command, before servo "
                    f"{e.servo}'s {e.name} answer was due ({x.options.timeout_ns / 1e6:g} ms)")
    elif f.truncated:
        if f.at_end:
            return f"{_cut(f)}: the capture ended inside this frame"
    elif x.paired is None and x.d.servo is not None and f.checksum_ok and before_capture(x):
        return f"{x.d.name} response from servo {x.d.servo} answers a command sent before the capture started"
    return None


# -- parameters -----------------------------------------------------------
@rule("param.servo_id", "error", "1.2", "broadcast id where the command does not allow it (reads, pings)",
      on=COMMAND, needs=("broadcast", "sync"))
def _servo_id(x: FrameFacts) -> Result:
    d = x.d
    if d.servo == BROADCAST and d.frame.cmd_id not in BROADCAST_OK and d.name != "unknown":
        return f"{d.name} to 0xFF (broadcast): only position commands may address all servos"
    if d.frame.cmd_id == Cmd.SYNC:
        bad = [i + 1 for i, r in enumerate(d.fields.get("records", ()))
               if isinstance(r, dict) and r.get("servo_id") == BROADCAST]
        if bad:
            return f"sync record {', '.join(map(str, bad))} addresses 0xFF (broadcast)"
    return None


@rule("param.position_range", "error", "6.2-13.2", "single-turn beyond +/-1800, multi-turn beyond +/-3,686,400",
      on=COMMAND, cmds=(*SINGLE_TURN, *MULTI_TURN, Cmd.SYNC))
def _position_range(x: FrameFacts) -> Result:
    out = []
    for cmds, limit in ((SINGLE_TURN, 1800), (MULTI_TURN, 3_686_400)):
        for where, r in _records(x.d, cmds):
            p = r.get("position")
            if p is not None and abs(p) > limit:
                out.append(f"{_at(where)}position {p} ({p / 10:g} deg) is beyond +/-{limit} ({limit / 10:g} deg)")
    return out


@rule("param.accel_min", "warning", "7.2", "accel or decel below 20 ms (no effect, sections 7-12)",
      on=COMMAND, cmds=(*WITH_ACCEL, Cmd.SYNC))
def _accel_min(x: FrameFacts) -> Result:
    # 0 means "no ramp" and is what it says; 1-19 ms are silently ignored by the servo.
    out = []
    for where, r in _records(x.d, WITH_ACCEL):
        for name in ("accel", "decel"):
            v = r.get(name)
            if v is not None and 0 < v < 20:
                out.append(f"{_at(where)}{name} {v} ms is below 20 ms and has no effect")
    return out


@rule("param.accel_exceeds_time", "warning", "7.2", "accel + decel longer than the motion time",
      on=COMMAND, cmds=(Cmd.SINGLE_TURN_TIME, Cmd.MULTI_TURN_TIME, Cmd.SYNC))
def _accel_exceeds_time(x: FrameFacts) -> Result:
    out = []
    for where, r in _records(x.d, (Cmd.SINGLE_TURN_TIME, Cmd.MULTI_TURN_TIME)):
        if all(k in r for k in ("time", "accel", "decel")) and r["accel"] + r["decel"] > r["time"]:
            out.append(f"{_at(where)}accel {r['accel']} + decel {r['decel']} ms exceed the motion time {r['time']} ms")
    return out


@rule("param.speed_zero", "warning", "8.2", "speed-based move with speed 0", on=COMMAND,
      cmds=(Cmd.SINGLE_TURN_SPEED, Cmd.MULTI_TURN_SPEED, Cmd.SYNC))
def _speed_zero(x: FrameFacts) -> Result:
    return [f"{_at(where)}speed 0: the servo will not move"
            for where, r in _records(x.d, (Cmd.SINGLE_TURN_SPEED, Cmd.MULTI_TURN_SPEED)) if r.get("speed") == 0]


@rule("param.stop_mode", "error", "14.2", "stop mode not 0x10/0x11/0x12", on=COMMAND, cmds=(Cmd.STOP,))
def _stop_mode(x: FrameFacts) -> Result:
    mode = x.d.fields.get("mode")
    if mode is not None and mode not in STOP_MODES:
        return f"stop mode 0x{mode:02x}; the document has 0x10 release, 0x11 hold, 0x12 damping"
    return None


@rule("param.async_action", "error", "20.2", "activate action not 0/1", on=COMMAND, cmds=(Cmd.ASYNC_ACTIVATE,))
def _async_action(x: FrameFacts) -> Result:
    action = x.d.fields.get("action")
    if action is not None and action not in (0, 1):
        return f"activate action {action}; the document has 0 execute, 1 cancel"
    return None


@rule("param.data_id", "error", "21.2", "unknown data_id, or a write to a read-only status parameter (1-5)",
      on=COMMAND, cmds=(Cmd.READ_DATA, Cmd.WRITE_DATA))
def _data_id(x: FrameFacts) -> Result:
    data_id = x.d.fields.get("data_id")
    if data_id is None:
        return None
    info = DATA_IDS.get(data_id)
    if info is None:
        return f"data_id {data_id} is not a parameter of appendix A or B"
    if x.d.frame.cmd_id == Cmd.WRITE_DATA and not info.writable:
        return f"write to data_id {data_id} ({info.name}), a read-only status parameter"
    return None


@rule("param.config_value", "error", "23.2", "config value out of range (baud code, switches, id)",
      on=COMMAND, cmds=(Cmd.WRITE_DATA,))
def _config_value(x: FrameFacts) -> Result:
    f, d = x.d.fields, x.d
    data_id = f.get("data_id")
    info = None if data_id is None else DATA_IDS.get(data_id)
    if info is None or not info.writable or "value" not in f:
        return None
    size = (d.frame.length or 2) - 2
    if size != info.size:
        return (f"{info.name} (data_id {f['data_id']}) is {info.size} byte{'s' if info.size > 1 else ''}, "
                f"the write has {size}")
    v = f["value"]
    if info.low is not None and not info.low <= v <= info.high:
        what = {DataId.BAUD_RATE: f" (baud codes {min(BAUD_CODES)}-{max(BAUD_CODES)})"}.get(f["data_id"], "")
        return f"{info.name} {v} is outside {info.low}..{info.high}{what}"
    return None


# -- sequences ------------------------------------------------------------
@rule("seq.needs_stop", "warning", "15-17", "set origin, reset loop or damping while the servo was not released",
      on=COMMAND, cmds=(Cmd.DAMPING, Cmd.RESET_LOOP, Cmd.SET_ORIGIN))
def _needs_stop(x: FrameFacts) -> Result:
    d = x.d
    s = x.state.servos.get(d.servo) if d.servo is not None else None
    if s is None or s.motion is None or s.motion == RELEASED:
        return None
    if d.frame.cmd_id == Cmd.DAMPING and s.motion == "damping":
        return None  # damping is also effective from the damping state (16.2)
    return (f"{d.name} to servo {d.servo}, last left {s.motion}: effective only when released; "
            f"send stop (mode 0x10) first")


@rule("seq.async_without_write", "warning", "19-20", "activate with no async write before it", on=COMMAND,
      cmds=(Cmd.ASYNC_ACTIVATE,))
def _async_without_write(x: FrameFacts) -> Result:
    if not x.state.async_armed:
        return "async activate with no async write since the last activate: nothing is buffered"
    return None


@rule("seq.async_double_buffer", "info", "19.2", "second command to a servo with one already buffered (runs at once)",
      on=COMMAND, cmds=MOVES, needs=("armed",))
def _async_double_buffer(x: FrameFacts) -> Result:
    d = x.d
    s = x.state.servos.get(d.servo) if d.servo is not None else None
    if x.state.async_armed and s is not None and s.buffered:
        return f"servo {d.servo} already has a buffered command: this {d.name} runs at once"
    return None


@rule("seq.sync_inner_command", "error", "18.3", "sync with an inner command not in 18.3, or a length that disagrees",
      on=COMMAND, cmds=(Cmd.SYNC,))
def _sync_inner(x: FrameFacts) -> Result:
    f, d = x.d.fields, x.d
    if not all(k in f for k in ("cmd", "length", "count")):
        if d.frame.truncated or d.frame.length is None:
            return None
        return f"length {d.frame.length}: a sync has at least cmd, d and n (3 bytes)"
    inner, length, count = f["cmd"], f["length"], f["count"]
    if inner not in SYNC_LENGTHS:
        return f"inner command 0x{inner:02x} is not one of 18.3's synchronous commands"
    if length != SYNC_LENGTHS[inner]:
        name = REGISTRY[("command", inner)].name  # every inner command of 18.3 is one
        return f"per-servo length {length} for {name}; 18.3 (with the errata) has {SYNC_LENGTHS[inner]}"
    if d.frame.length != length * count + 3:
        return f"length {d.frame.length}, but d*n+3 = {length}*{count}+3 = {length * count + 3}"
    return None


@rule("param.sync_duplicate_servo", "error", "18.1", "one sync command addresses the same servo twice",
      on=COMMAND, cmds=(Cmd.SYNC,))
def _sync_duplicate(x: FrameFacts) -> Result:
    ids: list[Any] = [r.get("servo_id") for r in x.d.fields.get("records", ()) if isinstance(r, dict)]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        return f"servo {', '.join(map(str, dup))} appears more than once"
    return None


# -- timing ---------------------------------------------------------------
# A timing rule decides on bounds (DESIGN "Byte times"): it fires only when the whole interval is
# beyond its limit, and counts the case as undecided where the bounds straddle it.
UNDECIDED_NOUNS = {"timing.command_interval": "intervals", "timing.command_interval_slow": "intervals",
                   "timing.intra_frame_gap": "pauses inside frames", "timing.response_latency": "latencies"}


@rule("timing.command_interval", "warning", "1.3", "next command started less than 5 ms after the previous",
      on=COMMAND, needs_time=True, needs=("fast",))
def _interval(x: FrameFacts) -> Result:
    # The later command first: it is the one that came too soon (too late, below).
    ev, o = x.event, x.options
    lo, hi = ev.interval_lo_ns, ev.interval_hi_ns
    if ev.interval_ns is None or lo is None or hi is None or x.prev_command is None:
        return None
    if hi < o.interval_min_ns:
        return ((x.n, x.prev_command.n),
                f"{ms(ev.interval_ns, lo, hi)} after the previous command; the document recommends "
                f"{o.interval_min_ns / 1e6:g}-{o.interval_max_ns / 1e6:g} ms")
    if lo < o.interval_min_ns:
        straddled(x.undecided, "timing.command_interval", lo, hi)
    return None


@rule("timing.command_interval_slow", "info", "1.3", "more than 10 ms between commands of a burst", on=COMMAND,
      needs_time=True, needs=("slow",))
def _interval_slow(x: FrameFacts) -> Result:
    ev, o = x.event, x.options
    lo, hi = ev.interval_lo_ns, ev.interval_hi_ns
    if ev.interval_ns is None or lo is None or hi is None or x.prev_command is None:
        return None
    if hi <= o.interval_max_ns or lo > o.burst_gap_ns:
        return None  # within the recommendation, or certainly a pause between bursts
    if lo > o.interval_max_ns and hi <= o.burst_gap_ns:
        return ((x.n, x.prev_command.n),
                f"{ms(ev.interval_ns, lo, hi)} after the previous command, more than the recommended "
                f"{o.interval_max_ns / 1e6:g} ms")
    straddled(x.undecided, "timing.command_interval_slow", lo, hi)
    return None


@rule("timing.intra_frame_gap", "warning", "1.1", "gap inside a frame", needs_time=True)
def _intra_frame_gap(x: FrameFacts) -> Result:
    f, o = x.d.frame, x.options
    limit = o.gap_chars * o.char_ns
    if f.gap_lo_ns > limit:
        return (f"a pause of {f.gap_ns / 1e3:.0f} us ({f.gap_ns / o.char_ns:.1f} characters) inside the frame"
                + ("" if f.gap_lo_ns == f.gap_hi_ns else f", {f.gap_lo_ns / 1e3:.0f}-{f.gap_hi_ns / 1e3:.0f} us"))
    if f.gap_hi_ns > limit and f.t_ns is not None:
        straddled(x.undecided, "timing.intra_frame_gap", f.gap_lo_ns, f.gap_hi_ns)
    return None


@rule("timing.response_latency", "info", "5.3", "response latency above a threshold", on=RESPONSE, needs_time=True,
      needs=("late",))
def _latency(x: FrameFacts) -> Result:
    ev, limit = x.event, x.options.latency_max_ns
    lat, lo, hi, req = ev.latency_ns, ev.latency_lo_ns, ev.latency_hi_ns, ev.request_in
    if lat is None or lo is None or hi is None or req is None or hi <= limit:
        return None
    if lo > limit:
        # The response first: the latency is its own (like Wireshark's "Time" on a reply).
        return ((x.n, req), f"answered {ms(lat, lo, hi)} after the command, more than {limit / 1e6:g} ms")
    straddled(x.undecided, "timing.response_latency", lo, hi)
    return None


# -- responses ------------------------------------------------------------
@rule("resp.missing", "warning", "2", "an answer that was due did not come (fixed, or optional with the switch on)",
      on=UNANSWERED)
def _missing(x: Facts) -> Result:
    out = []
    for e in x.unanswered:
        if owed(x.state, e) and not ended_early(x, e):
            kind = "fixed" if e.fixed else "optional (the servo has its response switch on)"
            if e.owed_by:
                why = f"; frame {e.owed_by[0].n} was sent to it before its answer came"
            elif e.after is not None:
                why = f"; it was sent before frame {e.after.n} was answered"
            else:
                why = f"; its response is {kind}"
            out.append(((e.command.n,), f"no {e.name} response from servo {e.servo}{why}"))
    return out


@rule("resp.unsolicited", "error", "1.1", "response with no command to answer (second master, echo)", on=RESPONSE,
      needs=("unpaired",))
def _unsolicited(x: FrameFacts) -> Result:
    if x.paired is None and x.d.servo is not None and x.d.frame.checksum_ok and not before_capture(x):
        return f"{x.d.name} response from servo {x.d.servo} answers no command"
    return None


@rule("resp.collision", "error", "1.1", "command sent while a response was still due", on=(COMMAND, RESPONSE),
      needs=("collided",))
def _collision(x: FrameFacts) -> Result:
    # On the later command in both cases: to a servo that still owed an answer (found when it is
    # sent), or to another servo before an answer that then came (found when the answer comes).
    if x.collided:
        return [((x.n, e.command.n), f"sent to servo {e.servo} while its {e.name} answer to frame {e.command.n} "
                 f"was still due ({_ago(x, e)}; timeout {x.options.timeout_ns / 1e6:g} ms)")
                for e in x.collided]
    if x.paired is not None and x.meanwhile is not None:
        return ((x.meanwhile.n, x.n, x.paired.command.n),
                f"sent while servo {x.d.servo} still owed frame {x.paired.command.n} its {x.paired.name} answer "
                f"(frame {x.n})")
    return None


def _ago(x: FrameFacts, e: Expectation) -> str:
    a, b = e.request.frame, x.d.frame
    assert b.t_ns is not None and a.t_end_ns is not None  # only found with times
    lo, hi = end_bounds(a)
    return f"{ms(max(0, b.t_ns - a.t_end_ns), max(0, earliest(b) - hi), max(0, latest(b) - lo))} after it"


@rule("resp.out_of_order", "warning", "18.4", "sync replies not in record order", on=RESPONSE, needs=("ahead",))
def _out_of_order(x: FrameFacts) -> Result:
    if x.ahead and x.paired is not None:  # an answer ahead of this one is in its group
        ahead = ", ".join(str(e.servo) for e in x.ahead)
        return (f"servo {x.d.servo} answered sync frame {x.paired.command.n} "
                f"after servo{'s' if len(x.ahead) > 1 else ''} {ahead}, listed after it "
                f"(the servos answer in record order)")
    return None


@rule("resp.failure", "warning", "6.3", "result byte 0x00", on=RESPONSE, cmds=OPTIONAL_ACK)
def _failure(x: FrameFacts) -> Result:
    if x.d.fields.get("result") == 0:
        return f"servo {x.d.servo} reports failure (result 0x00) for {x.d.name}"
    return None


_NOT_PROTECTION = ("executing", "execution_error")
_PROTECTION = sum(1 << b for b, name in enumerate(STATUS_BITS) if name not in _NOT_PROTECTION)


@rule("servo.protection", "warning", "appendix A",
      "status bits for stall, over/under-voltage, overcurrent, overpower, overtemperature", on=RESPONSE,
      cmds=(Cmd.DATA_MONITOR, Cmd.READ_DATA), bits=("status", _PROTECTION))
def _protection(x: FrameFacts) -> Result:
    flags = x.d.units.get("status_flags")
    if not flags:
        return None
    raised = [f for f in flags if f not in _NOT_PROTECTION]
    s = x.state.servos.get(x.d.servo) if x.d.servo is not None else None
    before = set(s.status_flags) if s else set()
    new = [f for f in raised if f not in before]  # report when a protection starts, not every poll
    if new:
        return f"servo {x.d.servo}: {', '.join(new)} protection"
    return None


@rule("config.changed", "info", "appendix B", "servo id, baud rate or response switch changed on the bus",
      on=COMMAND, cmds=(Cmd.WRITE_DATA,))
def _config_changed(x: FrameFacts) -> Result:
    f = x.d.fields
    if (f.get("data_id") in (DataId.RESPONSE_SWITCH, DataId.SERVO_ID, DataId.BAUD_RATE) and "value" in f
            and x.d.frame.checksum_ok):
        v = f["value"]
        what = {DataId.RESPONSE_SWITCH: f"response switch {'on' if v == 1 else 'off'}",
                DataId.SERVO_ID: f"servo id {x.d.servo} -> {v}",
                DataId.BAUD_RATE: f"baud rate -> {BAUD_CODES.get(v, f'code {v}')}"}[f["data_id"]]
        return f"servo {x.d.servo}: {what}"
    return None
