"""The selected record: its field tree (raw and unit values, document section, pairing,
findings) and its bytes, with the bytes of the field under the tree's cursor highlighted."""
from __future__ import annotations

from collections.abc import Iterator

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Static, Tree
from textual.widgets.tree import TreeNode

from analyzer.model import Decoded, Event
from analyzer.output.summary import spans, tree
from analyzer.output.text import _analysis_tree

Span = tuple[int, int] | None  # the bytes of the frame a node of the tree is about
# The tree's labels for the frame's parts, by the names `spans` gives them.
_PART = {"Header": "header", "Command ID": "cmd_id", "Length": "length", "Checksum": "checksum"}
WIDTH = 16  # bytes a hex row


class HexPane(Static):
    DEFAULT_CSS = "HexPane { width: 58; height: 100%; border-left: solid $primary-darken-2; padding: 0 1; }"

    lit = b""  # the bytes highlighted

    def show(self, raw: bytes, span: tuple[int, int] | None) -> None:
        self.lit = raw[span[0] : span[1]] if span else b""
        text = Text()
        for row in range(0, len(raw), WIDTH):
            text.append(f"{row:04x}  ", style="dim")
            for j, b in enumerate(raw[row : row + WIDTH]):
                at = row + j
                lit = span is not None and span[0] <= at < span[1]
                text.append(f"{b:02x}", style="reverse bold" if lit else "")
                text.append(" ")
            text.append("\n")
        self.update(text)


class Detail(Horizontal):
    DEFAULT_CSS = """
    Detail { height: 40%; min-height: 6; border-top: solid $primary-darken-2; }
    Detail Tree { width: 1fr; height: 100%; }
    """

    def compose(self) -> ComposeResult:
        t: Tree[Span] = Tree("no frame", id="fields")
        t.show_root = True
        yield t
        yield HexPane(id="hex")

    def show(self, ev: Event | None) -> None:
        t: Tree[Span] = self.query_one(Tree)
        hexpane = self.query_one(HexPane)
        t.clear()
        if ev is None:
            t.root.set_label(Text("no frame"))
            hexpane.show(b"", None)
            return
        item = ev.item
        raw = item.frame.raw if isinstance(item, Decoded) else item.raw
        if isinstance(item, Decoded):
            lines = tree(item)
            by_name = {name: (a, b) for a, b, name in spans(item)}
        else:
            lines = [f"Junk {item.n}: {len(item.raw)} bytes, {item.reason}", f"    Channel: {item.channel}"]
            by_name = {}
        t.root.set_label(Text(lines[0]))
        t.root.data = (0, len(raw))
        parents = {0: t.root}
        for line in lines[1:] + _analysis_tree(ev):
            depth = (len(line) - len(line.lstrip(" "))) // 4
            label = line.strip()
            name = label.split(":", 1)[0]
            node_span = by_name.get(_PART.get(name, name))
            if node_span is None and isinstance(item, Decoded) and name in item.fields:
                node_span = by_name.get("content")  # a layout with no fixed places: its content
            parent = parents.get(depth - 1, t.root)
            node = parent.add(Text(label), data=node_span, expand=True)
            parents[depth] = node
            for deeper in [d for d in parents if d > depth]:
                del parents[deeper]
        for node in _walk(t.root):
            node.allow_expand = bool(node.children)
        t.root.expand_all()
        hexpane.show(raw, None)
        self._raw = raw

    @on(Tree.NodeHighlighted)
    def _highlight(self, event: Tree.NodeHighlighted[Span]) -> None:
        self.query_one(HexPane).show(getattr(self, "_raw", b""), event.node.data)


def _walk(node: TreeNode[Span]) -> Iterator[TreeNode[Span]]:
    yield node
    for child in node.children:
        yield from _walk(child)
