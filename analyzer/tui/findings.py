"""The Findings tab: findings grouped by rule, with counts and document sections; Enter jumps to the frame."""
from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.binding import Binding
from textual.widgets import Tree

from analyzer.index import FrameIndex
from analyzer.model import Finding
from analyzer.rules import RULES

from .messages import Jump

SHOWN = 500  # findings listed per rule (the count is of all)


class FindingsTree(Tree[str | int]):  # a rule's node holds its id, a finding's its frame index
    HELP_TITLE = "Findings tab"
    BINDINGS = [Binding("enter", "select_cursor", "Open a rule / go to the finding's frame")]
    DEFAULT_CSS = "FindingsTree { height: 1fr; }"

    def __init__(self, **kw: Any) -> None:
        super().__init__("Findings", **kw)
        self.show_root = False
        self.shown = 0  # findings in the tree

    def show(self, index: FrameIndex) -> None:
        """All findings so far; rules open before stay open, the cursor stays on its line."""
        opened = {n.data for n in self.root.children if n.is_expanded}
        line = self.cursor_line
        frames = index.findings.copy()  # one step under the GIL: the index thread adds to it meanwhile
        self.shown = len(frames)
        by_rule: dict[str, list[Finding]] = {}
        for in_frame in frames.values():
            for f in in_frame:
                by_rule.setdefault(f.rule, []).append(f)
        self.clear()
        order = list(RULES)
        for rule in sorted(by_rule, key=lambda r: order.index(r) if r in order else len(order)):
            found = by_rule[rule]
            first = found[0]
            r = RULES.get(rule)
            what = f" - {r.description}" if r is not None else ""
            node = self.root.add(Text(f"{rule} ({first.severity}, section {first.section or '-'}): {len(found)}{what}"),
                                 data=rule, expand=len(by_rule) == 1 or rule in opened)
            for f in found[:SHOWN]:
                node.add_leaf(Text(f"frame {f.frames[0]}: {f.message}"), data=f.frames[0] - 1)
            if len(found) > SHOWN:
                node.add_leaf(f"... {len(found) - SHOWN} more (filter: findings contains {rule})")
        if not by_rule:
            self.root.add_leaf("no findings" + ("" if index.done else " yet"))
        self.cursor_line = max(0, line)  # first on the first rule: Enter opens it, on a finding jumps to its frame

    def on_tree_node_selected(self, event: Tree.NodeSelected[str | int]) -> None:
        if isinstance(event.node.data, int):
            event.stop()
            self.post_message(Jump(event.node.data))
