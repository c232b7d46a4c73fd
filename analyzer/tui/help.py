"""`?`: every key of the app and its widgets, with what it does."""
from __future__ import annotations

from collections.abc import Iterable

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.dom import DOMNode
from textual.screen import ModalScreen
from textual.widgets import Static

KEY_NAMES = {"slash": "/", "question_mark": "?", "escape": "Esc", "pageup": "PgUp", "pagedown": "PgDn",
             "home": "Home", "end": "End", "enter": "Enter", "up": "Up", "down": "Down"}


def bindings_text(owners: Iterable[type[DOMNode]]) -> str:
    lines = []
    for owner in owners:
        title = getattr(owner, "HELP_TITLE", owner.__name__)
        lines.append(f"[b]{title}[/b]")
        for b in owner.BINDINGS:
            if isinstance(b, Binding):
                keys = ", ".join(KEY_NAMES.get(k.strip(), k.strip()) for k in b.key.split(","))
                lines.append(f"  {keys:<22} {b.description}")
        lines.append("")
    return "\n".join(lines)


class HelpScreen(ModalScreen[None]):
    BINDINGS = [Binding("escape,q,question_mark", "app.pop_screen", "Close the help")]
    DEFAULT_CSS = """
    HelpScreen { align: center middle; }
    HelpScreen > VerticalScroll { width: 76; height: 80%; border: thick $primary; background: $surface;
                                  padding: 1 2; }
    """

    def __init__(self, text: str):
        super().__init__()
        self.text = text

    def compose(self) -> ComposeResult:
        with VerticalScroll():
            yield Static(self.text + "\nEsc, q or ? closes this.", markup=True)
