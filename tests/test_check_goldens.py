"""The check captures: a compliant master session and a misbehaving one (captures/make_captures.py).

The misbehaving capture's intended findings (captures/expected/misbehaving.rules.json)
come from the generator's own knowledge of which frame it built to trip which rule,
not from a run of the analyzer.
"""
import json
from collections import Counter

import pytest

from analyzer.analysis import analyze
from analyzer.pipeline import decode
from analyzer.rules import RULES
from analyzer.sources import open_capture

from conftest import ROOT

CAPTURES = ROOT / "captures"
INTENDED = json.loads((CAPTURES / "expected" / "misbehaving.rules.json").read_text())


def findings(name: str) -> list:
    capture = open_capture(str(CAPTURES / name))
    return [f for ev in analyze(decode(capture.chunks), quality=capture.timing) for f in ev.findings]


def by_rule(found) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for f in found:
        out.setdefault(f.rule, []).append(f.frames[0])
    return {rid: sorted(ns) for rid, ns in out.items()}


@pytest.fixture(scope="module")
def misbehaving():
    return findings("misbehaving.pcapng")


def test_intended_findings_cover_the_catalog():
    assert list(INTENDED) == list(RULES)
    assert all(INTENDED[rid] for rid in RULES)


@pytest.mark.parametrize("rule_id", list(RULES))
def test_misbehaving_trips_each_rule_on_its_frames_only(misbehaving, rule_id):
    assert by_rule(misbehaving).get(rule_id, []) == INTENDED[rule_id]


def test_misbehaving_has_nothing_unintended(misbehaving):
    assert by_rule(misbehaving) == INTENDED


def test_compliant_has_no_error_or_warning():
    found = findings("compliant.pcapng")
    assert [f for f in found if f.severity in ("error", "warning")] == []
    # Only the response switch being turned on, once per servo.
    assert Counter(f.rule for f in found) == {"config.changed": 3}


def jsonl(cli, name: str) -> list[dict]:
    result = cli("decode", f"captures/{name}", "--format", "jsonl")
    assert result.returncode == 0, result.stderr
    return [json.loads(line) for line in result.stdout.decode().splitlines()]


def test_misbehaving_through_the_command_line(cli):
    records = jsonl(cli, "misbehaving.pcapng")
    got: dict[str, list[int]] = {}
    for r in records:
        if r["type"] == "finding":
            got.setdefault(r["rule"], []).append(r["frames"][0])
    assert {k: sorted(v) for k, v in got.items()} == INTENDED
    # Each finding follows the record it is attached to.
    anchor = None
    for r in records:
        if r["type"] != "finding":
            anchor = r
        else:
            assert r["rule"] in anchor["findings"]
    frames = {r["n"]: r for r in records if r["type"] == "frame"}
    assert frames[50]["request_in"] is None and frames[51]["request_in"] == 49  # the collision
    assert frames[50]["findings"] == ["resp.collision"]  # on the command that did not wait
    assert frames[54]["findings"] == ["resp.collision"] and frames[55]["request_in"] == 53  # the same servo
    assert frames[42]["response_in"] == []  # the missing read


def test_compliant_through_the_command_line(cli):
    records = jsonl(cli, "compliant.pcapng")
    assert [r["n"] for r in records if r["type"] != "finding"] == list(range(1, 73))
    assert not any(r["severity"] in ("error", "warning") for r in records if r["type"] == "finding")
    frames = [r for r in records if r["type"] == "frame"]
    # Every command that expects an answer got all of them, and every response answers one.
    for r in frames:
        if r["dir"] == "response":
            assert r["request_in"] is not None and r["latency_s"] < 0.01
        elif r["response_in"] is not None:
            assert r["response_in"], r
    sync_monitor = next(r for r in frames if r["cmd"] == "sync" and r["fields"]["cmd"] == 0x16)
    assert len(sync_monitor["response_in"]) == 3
    check = cli("check", "captures/compliant.pcapng")
    assert check.returncode == 0, check.stdout.decode() + check.stderr.decode()
    assert cli("check", "captures/compliant.pcapng", "--fail-on", "warning").returncode == 0
    assert cli("check", "captures/misbehaving.pcapng").returncode == 1
