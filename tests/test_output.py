"""The fast JSON-lines writer says exactly what the record dicts (the filter's view) say."""
import json

import pytest

from analyzer.analysis import analyze
from analyzer.output.jsonl import lines
from analyzer.output.records import finding_record, record
from analyzer.pipeline import decode
from analyzer.sources import open_capture

from conftest import ROOT

CAPTURES = sorted(p for p in (ROOT / "captures").iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))


@pytest.mark.parametrize("path", CAPTURES, ids=lambda p: p.name)
def test_lines_equal_records(path):
    seen = 0
    for ev in analyze(decode(open_capture(str(path)).chunks)):
        first, *rest = lines(ev)
        assert json.loads(first) == record(ev)
        assert [json.loads(x) for x in rest] == [finding_record(f) for f in ev.findings]
        seen += 1
    assert seen
