"""Request/response pairing, like Wireshark's "Response in" / "Request in" / "Time".

A command opens expectations: one for its servo, or one per record of a sync
command (the servos answer in record order, section 18.4); a broadcast (0xFF),
a damaged command and the commands without a response open none. A response
takes the oldest open expectation with its cmd_id and servo id (in a sync
group, the servos before it that have not answered have missed their turn and
close unanswered). An expectation closes when it is answered; when its timeout passes (captures with times);
when a later command addresses the same servo (the master has moved on); after
`max_commands` later commands, or `max_records` later records of any kind
(captures without times, so memory stays bounded); or at the end of the
capture. What closes unanswered is reported to the rules, which decide whether
it was due (fixed responses always; optional ones when the servo was known to
answer them both when the command was sent and when it closed).
"""
from __future__ import annotations

from dissectors import lookup

from .model import Decoded, Event
from .state import BROADCAST, BusState


class Expectation:
    __slots__ = ("command", "cmd_id", "servo", "fixed", "deadline_ns", "seq", "group", "index", "record",
                 "switch_on")

    def __init__(self, command: Event, cmd_id: int, servo: int, fixed: bool, deadline_ns: int | None,
                 seq: int, group: list[Expectation] | None, index: int, record: int = 0,
                 switch_on: bool | None = None):
        self.command = command
        self.cmd_id = cmd_id
        self.servo = servo
        self.fixed = fixed  # a fixed response (section 2): always due
        self.deadline_ns = deadline_ns
        self.seq = seq  # the command count when it opened
        self.group = group  # the expectations of one sync command, in record order
        self.index = index
        self.record = record  # the record count when it opened
        self.switch_on = switch_on  # the servo's response switch as known when the command was sent


class Pairer:
    def __init__(self, state: BusState, *, timeout_ns: int, char_ns: int = 0, max_commands: int = 32,
                 max_records: int = 1024):
        self.state = state
        # A byte's time is when it has fully arrived, so the response's first byte began one
        # character before its time: latency is the silence between command and response.
        self.char_ns = char_ns
        self.timeout_ns = timeout_ns
        self.max_commands = max_commands
        self.max_records = max_records  # more than the longest sync data monitor's responses
        self.open: list[Expectation] = []
        self.commands = 0
        self.records = 0
        self.last_command: Event | None = None

    def command(self, ev: Event, d: Decoded) -> list[Expectation]:
        """Open what `d` expects; returns the expectations this command closed unanswered."""
        self.commands += 1
        closed = []
        if self.open:
            # A broadcast moves every servo but asks none of them: it supersedes no question.
            targets = set(self.state.targets(d)) if d.servo != BROADCAST else set()
            closed = [e for e in self.open if e.servo in targets or self.commands - e.seq > self.max_commands]
            if closed:
                self._close(closed)
        self.last_command = ev
        self._expect(ev, d)
        return closed

    def record(self) -> list[Expectation]:
        """Count one record of any kind; close the expectations `max_records` records old."""
        self.records += 1
        if not self.open:
            return []
        return self._close_oldest(lambda e: self.records - e.record > self.max_records)

    def _switch(self, servo: int) -> bool | None:
        s = self.state.servos.get(servo)
        return None if s is None else s.answers_optional

    def _expect(self, ev: Event, d: Decoded) -> None:
        f = d.frame
        if f.checksum_ok is not True or d.malformed or d.servo == BROADCAST:
            return  # a servo ignores a damaged command; a broadcast is never answered
        spec = lookup(f.kind, f.cmd_id)
        deadline = None if f.t_end_ns is None else f.t_end_ns + self.timeout_ns
        if spec is not None and spec.name == "sync":
            inner = lookup("command", d.fields["cmd"])
            if inner is None or inner.response == "none":
                return
            group: list[Expectation] = []
            for i, sid in enumerate(self.state.targets(d)):
                if sid != BROADCAST:
                    group.append(Expectation(ev, inner.cmd_id, sid, inner.response == "fixed", deadline,
                                             self.commands, group, i, self.records, self._switch(sid)))
            new = group
        elif spec is None or spec.response == "none" or d.servo is None:
            return
        else:
            new = [Expectation(ev, f.cmd_id, d.servo, spec.response == "fixed", deadline, self.commands, None, 0,
                               self.records, self._switch(d.servo))]
        ev.response_in = []
        ev.waiting += len(new)
        self.open += new

    def response(self, ev: Event, d: Decoded) -> tuple[Expectation | None, list[Expectation], Event | None]:
        """(the expectation `d` answers or None, those it skipped in a sync group, a command sent meanwhile)."""
        f = d.frame
        for i, e in enumerate(self.open):
            # read/write data answers echo the data_id (ERRATA 13, 15): it must be the one asked for
            if e.cmd_id == f.cmd_id and e.servo == d.servo and (
                    f.cmd_id not in (0x03, 0x04) or d.fields.get("data_id") == e.command.item.fields.get("data_id")):
                break
        else:
            return None, [], None
        if e.group:
            skipped = [x for x in e.group[: e.index] if x in self.open]
            self._close([*skipped, e])
        else:  # the common case: one question, one answer
            skipped = []
            del self.open[i]
            e.command.waiting -= 1
        cmd = e.command
        cmd.response_in.append(f.n)
        ev.request_in = cmd.n
        t_end = cmd.item.frame.t_end_ns
        if f.t_ns is not None and t_end is not None:
            ev.latency_ns = max(0, f.t_ns - self.char_ns - t_end)
        if not e.fixed:
            self.state.servo(e.servo).answers_optional = True
        meanwhile = self.last_command if self.last_command is not cmd else None
        return e, skipped, meanwhile

    def expire(self, t_ns: int) -> list[Expectation]:
        """Close the expectations whose timeout has passed by `t_ns`."""
        if not self.open:
            return []
        return self._close_oldest(lambda e: e.deadline_ns is not None and e.deadline_ns < t_ns)

    def _close_oldest(self, done) -> list[Expectation]:
        """Close the leading expectations for which `done` holds: they are open in
        time and record order, so the ones that have waited too long are at the front."""
        k = 0
        for e in self.open:
            if not done(e):
                break
            k += 1
        if not k:
            return []
        closed = self.open[:k]
        self._close(closed)
        return closed

    def close_all(self) -> list[Expectation]:
        closed = list(self.open)
        self._close(closed)
        return closed

    def _close(self, closed: list[Expectation]) -> None:
        k = len(closed)
        if self.open[:k] == closed:  # expired or aged out: the oldest ones
            del self.open[:k]
        else:
            gone = set(map(id, closed))
            self.open = [e for e in self.open if id(e) not in gone]
        for e in closed:
            e.command.waiting -= 1
