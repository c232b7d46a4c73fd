"""The compliance report of `check` (DESIGN "Sinks"): what the rules found, as text, JSON or JUnit XML.

A report is filled one event at a time and keeps no events: per rule a count,
the first frames and the first message, and the findings themselves only when
the output lists them all (JSON, JUnit).
"""
from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from typing import TextIO

from analyzer.analysis import active_rules
from analyzer.bounds import Undecided, undecided_line
from analyzer.model import ESTIMATED, EXACT, NONE, Event, Finding
from analyzer.options import SEVERITIES, Options
from analyzer.rules import RULES, UNDECIDED_NOUNS, Rule

from .stats import Extent, undecided_json, undecided_lines
from .summary import plural

FIRST_FRAMES = 5  # frame numbers shown per rule in the text report
_QUALITY = {EXACT: "exact (sample clock)", ESTIMATED: "estimated (from read times)", NONE: "none (no times)"}


class Tally:
    """One rule's findings in brief."""

    __slots__ = ("severity", "count", "frames", "message")

    def __init__(self, severity: str, message: str):
        self.severity = severity
        self.count = 0
        self.frames: list[int] = []
        self.message = message

    def add(self, f: Finding) -> None:
        self.count += 1
        # A finding's first frame is the one it is about (the later command of an interval, the response...);
        # one more than shown tells that there are more.
        if len(self.frames) <= FIRST_FRAMES and f.frames and f.frames[0] not in self.frames:
            self.frames.append(f.frames[0])


class CheckReport:
    def __init__(self, capture: str, timing: str, fail_on: str, levels: dict[str, str], char_ns: int, *,
                 keep_findings: bool, min_severity: str = SEVERITIES[0]) -> None:
        self.capture = capture
        self.timing = timing
        self.fail_on = fail_on
        # Findings below min_severity do not count: neither their rules nor they are reported.
        self.min_severity = min_severity
        self.active: list[Rule] = [r for r in active_rules(Options(levels=levels))
                                   if at_or_above(levels.get(r.id, r.severity), min_severity)]
        self.extent = Extent(char_ns)
        self.tallies: dict[str, Tally] = {}
        self.findings: list[Finding] | None = [] if keep_findings else None
        self.left_out = 0  # findings below min_severity: not reported, but said to be there
        self.undecided: dict[str, Undecided] = {}  # the analysis's: rule id -> cases its bounds left undecided

    def add(self, ev: Event) -> None:
        self.extent.add(ev.item)
        for f in ev.findings:
            if not at_or_above(f.severity, self.min_severity):
                self.left_out += 1
                continue
            tally = self.tallies.get(f.rule)
            if tally is None:
                tally = self.tallies[f.rule] = Tally(f.severity, f.message)
            tally.add(f)
            if self.findings is not None:
                self.findings.append(f)

    @property
    def counts(self) -> dict[str, int]:
        counts = {s: 0 for s in reversed(SEVERITIES)}
        for t in self.tallies.values():
            counts[t.severity] += t.count
        return counts

    @property
    def left_out_text(self) -> str | None:
        """`3 findings below error left out (--min-severity)`, when --min-severity hides any level."""
        if self.min_severity == SEVERITIES[0]:
            return None
        return f"{plural(self.left_out, 'finding')} below {self.min_severity} left out (--min-severity)"

    @property
    def failed(self) -> bool:
        return any(n for s, n in self.counts.items() if at_or_above(s, self.fail_on))

    @property
    def not_run(self) -> list[str]:
        """The active timing rules, when the capture has no times for them to look at."""
        return [r.id for r in self.active if r.needs_time] if self.timing == NONE else []

    def fired(self) -> list[tuple[Rule, Tally]]:
        """The rules that fired, most severe first, then in catalog order."""
        rank = {s: i for i, s in enumerate(SEVERITIES)}
        order = {rid: i for i, rid in enumerate(RULES)}
        return sorted(((RULES[rid], t) for rid, t in self.tallies.items()),
                      key=lambda rt: (-rank[rt[1].severity], order[rt[0].id]))


def at_or_above(severity: str, level: str) -> bool:
    return SEVERITIES.index(severity) >= SEVERITIES.index(level)


def _first_frames(frames: list[int]) -> str:
    shown = ", ".join(map(str, frames[:FIRST_FRAMES]))
    return shown + (", ..." if len(frames) > FIRST_FRAMES else "")


# -- text -------------------------------------------------------------------
def write_text(report: CheckReport, out: TextIO) -> None:
    e = report.extent
    duration = "" if e.duration_ns is None else f", {e.duration_ns / 1e9:.6f} s"
    lines = [f"{report.capture}: {plural(e.frames, 'frame')}, {plural(e.junk_bytes, 'junk byte')}, "
             f"timing {e.timing(_QUALITY[report.timing])}{duration}"]
    if report.not_run:
        lines.append(f"not run, the capture has no times: {', '.join(report.not_run)}")
    fired = report.fired()
    lines.append("")
    if fired:
        id_w = max(len(r.id) for r, _ in fired)
        count_w = max(len(str(t.count)) for _, t in fired) + 1
        for r, t in fired:
            lines.append(f"{t.severity:<7}  {r.id:<{id_w}}  {'x' + str(t.count):<{count_w}}  "
                         f"section {r.section}  frames {_first_frames(t.frames)}  {r.description}")
            lines.append(f"         {t.message}")
    else:
        lines.append("no findings")
    undecided = undecided_json(report.undecided)
    if undecided:
        lines += ["", "undecided (bounds straddle the limit: no finding)"]
        lines += ["  " + line for line in undecided_lines(undecided)]
    c = report.counts
    lines += ["", f"{plural(c['error'], 'error')}, {plural(c['warning'], 'warning')}, {c['info']} info; "
              f"fail-on {report.fail_on}: {'FAIL' if report.failed else 'PASS'}"
              + (f"; {report.left_out_text}" if report.left_out_text else "")]
    out.write("\n".join(lines) + "\n")


# -- JSON -------------------------------------------------------------------
def write_json(report: CheckReport, out: TextIO) -> None:
    """One key a line and one finding a line, written as it goes: a long capture's findings are never one string."""
    e = report.extent
    head = {
        "capture": report.capture,
        "timing": report.timing,
        "timing_bounds": e.widths_json(),
        "frames": e.frames,
        "junk_bytes": e.junk_bytes,
        "duration_s": None if e.duration_ns is None else e.duration_ns / 1e9,
    }
    tail = {
        "counts": report.counts,
        "rules": {r.id: report.tallies[r.id].count if r.id in report.tallies else 0 for r in report.active},
        "not_run": report.not_run,
        "undecided": undecided_json(report.undecided),
        "result": "fail" if report.failed else "pass",
        "fail_on": report.fail_on,
        "min_severity": report.min_severity,
        "left_out": report.left_out,  # findings below min_severity, not listed nor counted above
    }
    out.write("{\n")
    for key, value in head.items():
        out.write(f"  {_member(key, value)},\n")
    out.write('  "findings": [')
    for i, f in enumerate(report.findings or ()):  # kept: the JSON and JUnit sinks ask for them
        out.write(("\n    " if i == 0 else ",\n    ") + json.dumps(
            {"rule": f.rule, "severity": f.severity, "frames": list(f.frames), "message": f.message,
             "section": f.section}))
    out.write("\n  ],\n" if report.findings else "],\n")
    out.write(",\n".join(f"  {_member(key, value)}" for key, value in tail.items()) + "\n}\n")


def _member(key: str, value: object) -> str:
    """`"key": value` as json.dumps(indent=2) would write it one level in."""
    return f"{json.dumps(key)}: {json.dumps(value, indent=2)}".replace("\n", "\n  ")


# -- JUnit XML --------------------------------------------------------------
def write_junit(report: CheckReport, out: TextIO) -> None:
    """One testcase per active rule. A rule with findings at or above fail-on has one failure, of the most
    severe of them, whose text lists them all, one a line; findings below fail-on go to its system-out."""
    by_rule: dict[str, list[Finding]] = {}
    for f in report.findings or ():
        by_rule.setdefault(f.rule, []).append(f)
    not_run = set(report.not_run)
    properties = [("capture", report.capture), ("timing", report.timing), ("fail_on", report.fail_on)]
    if report.left_out_text:
        properties += [("min_severity", report.min_severity), ("left_out", str(report.left_out))]
    suite = junit_suite("servoshark check", properties)
    failures = skipped = 0
    undecided = undecided_json(report.undecided)
    for r in report.active:
        case = ET.SubElement(suite, "testcase", classname=f"servoshark.{r.id.split('.')[0]}", name=r.id)
        found = by_rule.get(r.id, [])
        if r.id in not_run:
            ET.SubElement(case, "skipped", message="the capture has no times")
            skipped += 1
        elif r.id in undecided and not found:
            # Not a pass: some cases could not be decided on the times' bounds.
            ET.SubElement(case, "skipped", message=undecided_line(UNDECIDED_NOUNS[r.id], undecided[r.id]))
            skipped += 1
        due = [f for f in found if at_or_above(f.severity, report.fail_on)]
        if due:
            worst = max((f.severity for f in due), key=SEVERITIES.index)
            junit_failure(case, worst, due[0].message, len(due), "finding",
                          f"section {r.section}: {r.description}\n" + "".join(_junit_line(f) + "\n" for f in due))
            failures += 1
        below = [_junit_line(f) for f in found if not at_or_above(f.severity, report.fail_on)]
        if r.id in undecided and found:
            below.append(undecided_line(UNDECIDED_NOUNS[r.id], undecided[r.id]))
        if below:
            ET.SubElement(case, "system-out").text = "\n".join(below) + "\n"
    write_junit_suite(suite, {"tests": len(report.active), "failures": failures, "errors": 0,
                              "skipped": skipped}, out)


def junit_suite(name: str, properties: Iterable[tuple[str, str]]) -> ET.Element:
    """A testsuite named `name` with its (name, value) properties, for the testcases to go in."""
    suite = ET.Element("testsuite", name=name)
    props = ET.SubElement(suite, "properties")
    for key, value in properties:
        ET.SubElement(props, "property", name=key, value=value)
    return suite


def junit_failure(case: ET.Element, kind: str, first: str, count: int, noun: str, text: str) -> None:
    """A testcase's one failure, whatever the number of things that failed it: the message is the first's
    and says how many more, the text lists them all (so `failures` counts the testcases that failed)."""
    more = f" (and {plural(count - 1, 'more ' + noun)})" if count > 1 else ""
    ET.SubElement(case, "failure", type=kind, message=first + more).text = text


def write_junit_suite(suite: ET.Element, counts: dict[str, int], out: TextIO) -> None:
    """The suite inside a testsuites of its name, both with the counts, as an XML document."""
    suites = ET.Element("testsuites", name=suite.get("name", ""))
    suites.append(suite)
    for element in (suites, suite):
        for key, value in counts.items():
            element.set(key, str(value))
    for element in suites.iter():
        _xml_safe(element)
    ET.indent(suites)
    out.write(ET.tostring(suites, encoding="unicode", xml_declaration=True) + "\n")


# What XML 1.0 cannot hold, not even as a character reference: the C0 controls but tab and line ends, lone
# surrogates (the undecodable bytes of a file name), U+FFFE and U+FFFF. A capture's path or bytes can have them.
_NOT_XML = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _escaped(text: str) -> str:
    """`text` with each character XML cannot hold written as its Python escape (\\x01, \\udcff)."""
    return _NOT_XML.sub(lambda m: ascii(m[0])[1:-1], text)


def _xml_safe(element: ET.Element) -> None:
    """Escape, in place, what XML cannot hold in the element's text, tail and attributes (the one place every
    JUnit document passes: ElementTree writes them raw, and no XML parser reads the file then)."""
    if element.text:
        element.text = _escaped(element.text)
    if element.tail:
        element.tail = _escaped(element.tail)
    for key, value in element.attrib.items():
        element.set(key, _escaped(value))


def _junit_line(f: Finding) -> str:
    return f"{f.severity}: frame{'s' if len(f.frames) > 1 else ''} {', '.join(map(str, f.frames))}: {f.message}"


SINKS = {"text": write_text, "json": write_json, "junit": write_junit}
