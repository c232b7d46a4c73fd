"""Messages the workers post to the app. Progress ones merge: only the newest matters."""
from __future__ import annotations

from dataclasses import dataclass

from textual.message import Message


@dataclass
class Indexed(Message):
    """More records are in the index (or analysed, or it is done)."""

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, Indexed)


@dataclass
class Filtered(Message):
    """The filter worker has looked at `seen` records and kept some."""

    generation: int
    seen: int

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, Filtered) and message.generation == self.generation


@dataclass
class RecordSelected(Message):
    """The cursor of the frame list is on record `i` (from 0), or on none."""

    i: int | None

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, RecordSelected)


@dataclass
class Jump(Message):
    """Show record `i` in the frame list (from the findings or servos tab)."""

    i: int
