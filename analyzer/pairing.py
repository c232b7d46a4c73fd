"""Request/response pairing, like Wireshark's "Response in" / "Request in" / "Time".

Open expectations are kept in the order they opened (what expires is at the front)
and by (servo, cmd_id) (what an answer looks up). A command opens expectations:
one for its servo, or one per record of a sync command (the servos answer in
record order, section 18.4); a broadcast (0xFF),
a damaged command and the commands without a response open none. A response
takes the oldest open expectation with its cmd_id and servo id; in a sync
group, one that comes after a later record's servo has answered is out of
order (a servo that never answers is missing, not out of order).

An expectation closes when it is answered; when its timeout passes (captures
with times); when its servo answers a later question (a servo answers in
order); at the end of the capture. A later command to the same servo
while its answer is still due does not close it when the capture has times:
the master did not wait (`resp.collision`), and the answer may still come.
Without times a later command to the same servo closes it (the master has
moved on), and so do `max_commands` later commands, or `max_records` later
records of any kind, so memory stays bounded. What closes unanswered is
reported to the rules, which decide whether it was due (fixed responses
always; optional ones when the servo was known to answer them both when the
command was sent and when it closed) and whether the capture ended before it
could be.

Latency is the silence between the command's last byte and the response's
first, with its bounds from those of the two bytes' times (DESIGN "Byte times").
"""
from __future__ import annotations

from dissectors import REGISTRY, Cmd, lookup
from dissectors.envelope import BROADCAST

from .model import Decoded, Event
from .state import BusState

# Why an expectation closed unanswered.
TIMEOUT, SUPERSEDED, AGED, END = "timeout", "superseded", "aged", "end"
# Read data and write data: their answers echo the data_id (ERRATA 13, 15), which must be the one asked for.
ECHO_DATA_ID = frozenset((Cmd.READ_DATA, Cmd.WRITE_DATA))


class Expectation:
    __slots__ = ("command", "request", "cmd_id", "servo", "fixed", "deadline_ns", "seq", "group", "index", "record",
                 "switch_on", "owed_by", "after", "closed_by", "answered")

    def __init__(self, command: Event, request: Decoded, cmd_id: int, servo: int, fixed: bool, deadline_ns: int | None,
                 seq: int, group: list[Expectation] | None, index: int, record: int = 0,
                 switch_on: bool | None = None):
        self.command = command
        self.request = request  # the command's frame, decoded (command.item)
        self.cmd_id = cmd_id
        self.servo = servo
        self.fixed = fixed  # a fixed response (section 2): always due
        self.deadline_ns = deadline_ns
        self.seq = seq  # the command count when it opened
        self.group = group  # the expectations of one sync command, in record order
        self.index = index
        self.record = record  # the record count when it opened
        self.switch_on = switch_on  # the servo's response switch as known when the command was sent
        self.owed_by: list[Event] = []  # later commands to its servo sent while it was due
        self.after: Event | None = None  # the command whose answer was due when this one was sent
        self.closed_by: str | None = None  # TIMEOUT, SUPERSEDED, AGED or END when closed unanswered
        self.answered = False

    @property
    def name(self) -> str:
        return REGISTRY[("command", self.cmd_id)].name


def owed(state: BusState, e: Expectation) -> bool:
    """Is `e`'s answer owed: a fixed response, or an optional one from a servo whose response
    switch was on when the command was sent and still is (the write that turns it on or off,
    data_id 33, may or may not be answered)?"""
    if e.fixed:
        return True
    s = state.servos.get(e.servo)
    return bool(e.switch_on and s is not None and s.answers_optional)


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
        self.open: list[Expectation] = []  # in the order they opened: the front is the oldest
        # The same by (servo, cmd_id), each list in that order: what an answer looks up.
        self.keyed: dict[tuple[int, int], list[Expectation]] = {}
        self.commands = 0
        self.records = 0
        self.last_command: Event | None = None

    def due(self, e: Expectation) -> bool:
        """Is its answer owed now, by a servo not known to be offline (which owes nothing)?"""
        s = self.state.servos.get(e.servo)
        return owed(self.state, e) and (s is None or s.online is not False)

    def command(self, ev: Event, d: Decoded) -> tuple[list[Expectation], list[Expectation]]:
        """Open what `d` expects. Returns (the expectations it closed unanswered, the ones still due to
        the servos it addresses: it was sent before they could be answered)."""
        self.commands += 1
        closed: list[Expectation] = []
        owed: list[Expectation] = []
        if self.open:
            # A broadcast moves every servo but asks none of them: it supersedes no question.
            targets = set(self.state.targets(d)) if d.servo != BROADCAST else set()
            timed = d.frame.t_ns is not None
            for e in self.open:
                if self.commands - e.seq > self.max_commands and e.deadline_ns is None:
                    e.closed_by = AGED
                    closed.append(e)
                elif e.servo in targets:
                    if not timed:
                        e.closed_by = SUPERSEDED
                        closed.append(e)
                    elif d.frame.checksum_ok and self.due(e):
                        e.owed_by.append(ev)
                        owed.append(e)
            if closed:
                self._close(closed)
        self.last_command = ev
        for e in self._expect(ev, d):
            e.after = next((o.command for o in owed if o.servo == e.servo), None)
        return closed, owed

    def front(self, t_ns: int | None) -> list[Expectation]:
        """Close what has waited too long by this record (the caller counted it in `records`):
        untimed expectations `max_records` records old, then timed ones whose timeout passed by
        `t_ns`. They are open in time and record order, so those are at the front."""
        closed: list[Expectation] = []
        records, open_ = self.records, self.open
        k = 0
        for e in open_:  # aged out first, then expired, as before
            if e.deadline_ns is None and records - e.record > self.max_records:
                e.closed_by = AGED
                k += 1
            else:
                break
        if t_ns is not None:
            for e in open_[k:]:
                if e.deadline_ns is not None and e.deadline_ns < t_ns:
                    e.closed_by = TIMEOUT
                    k += 1
                else:
                    break
        if k:
            closed = open_[:k]
            self._close(closed)
        return closed

    def _switch(self, servo: int) -> bool | None:
        s = self.state.servos.get(servo)
        return None if s is None else s.answers_optional

    def _expect(self, ev: Event, d: Decoded) -> list[Expectation]:
        f = d.frame
        if f.checksum_ok is not True or d.malformed or d.servo == BROADCAST:
            return []  # a servo ignores a damaged command; a broadcast is never answered
        spec = d.spec
        deadline = None if f.t_end_ns is None else f.t_end_ns + self.timeout_ns
        if spec is not None and spec.name == "sync":
            inner = lookup("command", d.fields["cmd"])
            if inner is None or inner.response == "none":
                return []
            group: list[Expectation] = []
            for i, sid in enumerate(self.state.targets(d)):
                if sid != BROADCAST:
                    group.append(Expectation(ev, d, inner.cmd_id, sid, inner.response == "fixed", deadline,
                                             self.commands, group, i, self.records, self._switch(sid)))
            new = group
        elif spec is None or spec.response == "none" or d.servo is None:
            return []
        else:
            new = [Expectation(ev, d, spec.cmd_id, d.servo, spec.response == "fixed", deadline, self.commands, None,
                               0, self.records, self._switch(d.servo))]
        ev.response_in = []
        ev.waiting += len(new)
        self.open += new
        keyed = self.keyed
        for e in new:
            key = (e.servo, e.cmd_id)
            same = keyed.get(key)
            if same is None:
                keyed[key] = [e]
            else:
                same.append(e)
        return new

    def response(self, ev: Event, d: Decoded
                 ) -> tuple[Expectation | None, list[Expectation], Event | None, list[Expectation]]:
        """(the expectation `d` answers or None, the later records of its sync group already answered
        (so this answer is out of record order), a command sent meanwhile that no collision was
        reported for yet, the expectations it closed: a servo answers in order, so its questions
        older than the one answered get no answer).

        An answer with a bad checksum answers what it says it does, or, with one answer due and
        the damage maybe in its servo id or data_id, that one: it came, damaged, and is no reason
        for a missing answer or a collision later."""
        f = d.frame
        servo, cmd_id = d.servo, f.cmd_id
        damaged = f.checksum_ok is False
        if damaged and len(self.open) == 1 and (self.open[0].servo, self.open[0].cmd_id) != (servo, cmd_id):
            servo, cmd_id = self.open[0].servo, self.open[0].cmd_id
        if servo is None or cmd_id is None:
            return None, [], None, []
        key = (servo, cmd_id)
        same = self.keyed.get(key)
        if same is None:
            return None, [], None, []
        if damaged:
            e = same[0]
        elif cmd_id in ECHO_DATA_ID:
            data_id = d.fields.get("data_id")
            found = next((e for e in same if e.request.fields.get("data_id") == data_id), None)
            if found is None:
                return None, [], None, []
            e = found
        else:
            e = same[0]
        same.remove(e)
        if not same:
            del self.keyed[key]
        self.open.remove(e)
        e.answered = True
        cmd = e.command
        cmd.waiting -= 1
        ahead = [x for x in e.group[e.index + 1:] if x.answered] if e.group is not None else []
        responses = cmd.response_in
        assert responses is not None  # opened with the expectation
        responses.append(f.n)
        ev.request_in = cmd.n
        c = e.request.frame
        t, te = f.t_ns, c.t_end_ns
        if t is not None and te is not None:
            # The bounds inline (model.earliest, latest, end_bounds): this runs for every answer.
            ch = self.char_ns
            silence_lo = (t if f.t_lo_ns is None else f.t_lo_ns) - ch - (te if c.end_hi_ns is None else c.end_hi_ns)
            silence_hi = (t if f.t_hi_ns is None else f.t_hi_ns) - ch - (te if c.end_lo_ns is None else c.end_lo_ns)
            silence_lo, silence_hi = max(0, silence_lo), max(0, silence_hi)
            ev.latency_ns = min(max(t - ch - te, silence_lo), silence_hi)
            ev.latency_lo_ns, ev.latency_hi_ns = silence_lo, silence_hi
        last = self.last_command
        meanwhile = last if last is not cmd and last is not None and last not in e.owed_by else None
        older = [x for x in self.open if x.servo == e.servo and x.seq < e.seq] if self.open else []
        for x in older:
            x.closed_by = SUPERSEDED
        if older:
            self._close(older)
        return e, ahead, meanwhile, older

    def expire(self, t_ns: int) -> list[Expectation]:
        """Close the expectations whose timeout has passed by `t_ns` (time passing with no record)."""
        k = 0
        for e in self.open:
            if e.deadline_ns is None or e.deadline_ns >= t_ns:
                break
            e.closed_by = TIMEOUT
            k += 1
        if not k:
            return []
        closed = self.open[:k]
        self._close(closed)
        return closed

    def close_all(self) -> list[Expectation]:
        closed = list(self.open)
        for e in closed:
            e.closed_by = END
        self._close(closed)
        return closed

    def _close(self, closed: list[Expectation]) -> None:
        k = len(closed)
        if self.open[:k] == closed:  # expired or aged out: the oldest ones
            del self.open[:k]
        else:
            gone = set(map(id, closed))
            self.open = [e for e in self.open if id(e) not in gone]
        keyed = self.keyed
        for e in closed:
            e.command.waiting -= 1
            key = (e.servo, e.cmd_id)
            same = keyed[key]
            same.remove(e)
            if not same:
                del keyed[key]
