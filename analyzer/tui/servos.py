"""The Servos tab: a row per servo seen, as of the selected record, with sparklines; Enter filters to one."""
from __future__ import annotations

from collections import Counter
from itertools import compress

from textual.binding import Binding
from textual.message import Message
from textual.widgets import DataTable

from analyzer.index import ERRONEOUS, FrameIndex
from analyzer.model import Decoded
from analyzer.state import BusState

BARS = "▁▂▃▄▅▆▇█"
POINTS = 24  # sparkline width
LOOK_BACK = 20_000  # records searched back for a servo's samples
COLUMNS = ("Servo", "Online", "Position", "Voltage", "Current", "Temp", "Status", "Last seen", "Frames", "Errors",
           "Position over time", "Current over time")


def sparkline(values: list[float]) -> str:
    if not values:
        return ""
    lo, hi = min(values), max(values)
    span = (hi - lo) or 1
    return "".join(BARS[min(len(BARS) - 1, int((v - lo) / span * len(BARS)))] for v in values)


def samples(index: FrameIndex, upto: int, servo: int) -> tuple[list[float], list[float]]:
    """Position (degrees) and current (mA) from the servo's answers before record `upto`, oldest first."""
    pos: list[float] = []
    cur: list[float] = []
    kind, sv = index.kind, index.servo
    i = upto
    stop = max(-1, upto - LOOK_BACK)
    while i > stop and (len(pos) < POINTS or len(cur) < POINTS):
        if kind[i] == 1 and sv[i] == servo:
            d = index.item(i)
            if isinstance(d, Decoded) and d.frame.checksum_ok and not d.malformed:
                if d.units.get("position_deg") is not None and len(pos) < POINTS:
                    pos.append(d.units["position_deg"])
                if "current" in d.fields and len(cur) < POINTS:
                    cur.append(d.fields["current"])
        i -= 1
    return pos[::-1], cur[::-1]


def silent(index: FrameIndex, upto: int) -> dict[int, int]:
    """Servo -> the last record up to `upto` whose fixed answer never came (resp.missing)."""
    out: dict[int, int] = {}
    for n, found in index.findings.copy().items():  # copied in one step: the index thread adds to it
        if n - 1 <= upto and any(f.rule == "resp.missing" for f in found) and index.servo[n - 1] >= 0:
            out[index.servo[n - 1]] = n - 1
    return out


def answered_after(index: FrameIndex, upto: int, servo: int, since: int) -> bool:
    """Whether the servo answered anything after record `since`, up to `upto`."""
    kind, sv = index.kind, index.servo
    return any(kind[i] == 1 and sv[i] == servo for i in range(upto, since, -1))


def counts(index: FrameIndex, upto: int) -> dict[int, tuple[int, int]]:
    """Frames and erroneous frames per servo, records 0..upto."""
    # Counted over the columns, in C: a Python loop a record took half a second on 1M records.
    servos = index.servo[:upto + 1]
    frames = Counter(servos)
    errors = Counter(compress(servos, map(ERRONEOUS.__and__, index.flags[:upto + 1])))
    return {s: (n, errors.get(s, 0)) for s, n in frames.items() if s >= 0}  # in the order first seen


def _t(index: FrameIndex, t_ns: int | None) -> str:
    t0 = index.t_ns(0) if index.count else None
    return "-" if t_ns is None or t0 is None else f"{(t_ns - t0) / 1e9:.3f} s"


def _v(value: object, fmt: str) -> str:
    return "-" if value is None else fmt.format(value)


class ServosTable(DataTable[str]):
    HELP_TITLE = "Servos tab"
    BINDINGS = [Binding("enter", "filter_servo", "Filter the list to this servo")]

    class Chosen(Message):
        def __init__(self, servo: int) -> None:
            super().__init__()
            self.servo = servo

    def on_mount(self) -> None:
        self.cursor_type = "row"
        self.add_columns(*COLUMNS)

    def show(self, index: FrameIndex, upto: int, state: BusState, per_servo: dict[int, tuple[int, int]]) -> None:
        row = self.cursor_row
        self.clear()
        missing = silent(index, upto)
        for sid in sorted(state.servos):
            s = state.servos[sid]
            pos, cur = samples(index, upto, sid)
            frames, errors = per_servo.get(sid, (0, 0))
            online = s.online
            if sid in missing and not answered_after(index, upto, sid, missing[sid]):
                online = False  # its last fixed answer did not come (analysis marks it missing)
            said = {True: "online", False: "offline", None: "?"}[online]
            self.add_row(str(sid), said, _v(s.position_deg, "{:.1f}°"), _v(s.voltage_v, "{:.3f} V"),
                         _v(s.current_ma, "{} mA"), _v(s.temperature_c, "{:.1f} °C"),
                         ",".join(s.status_flags) or "ok", _t(index, s.last_seen_ns), str(frames), str(errors),
                         sparkline(pos), sparkline(cur), key=str(sid))
        if self.row_count:
            self.move_cursor(row=min(row, self.row_count - 1))

    def action_filter_servo(self) -> None:
        if self.row_count:
            key = self.coordinate_to_cell_key(self.cursor_coordinate).row_key.value
            if key is not None:  # every row is added with its servo id as key
                self.post_message(self.Chosen(int(key)))
