"""The outputs say what the records know: the fast JSON-lines writer exactly what the record dicts
(the filter's view) say, and the text view each field, in units, with -x naming every byte."""
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analyzer.analysis import analyze
from analyzer.model import Chunk, Decoded
from analyzer.output.jsonl import lines
from analyzer.output.records import finding_record, record
from analyzer.output.summary import HEX_BYTES, hexdump, spans, summary
from analyzer.pipeline import decode
from analyzer.sources import open_capture
from dissectors import REGISTRY, build
from dissectors.envelope import envelope
from dissectors.syncasync import SYNC_INNER, SYNC_LENGTHS
from dissectors.units import NO_DATA_POSITION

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


# -- the text view ------------------------------------------------------------
SAMPLE = dict(servo_id=3, position=900, time=500, power=0, speed=300, accel=100, decel=100, mode=0x11, reset=1,
              result=1, action=0, data="ab" * 32, method=0x81, value=2, voltage=7400, current=100,
              temperature=2048, status=4, turns=1, data_id=1)
OPAQUE = {"start_monitor", "stop_monitor"}  # no published layout: any bytes


def _example(kind: str, spec) -> list[bytes]:
    """Frames of one spec: each sync inner command, each data_id width, else one frame."""
    if spec.name == "sync":
        return [build(kind, spec.cmd_id, cmd=inner, length=SYNC_LENGTHS[inner], count=2,
                      records=[dict(SAMPLE, servo_id=s) for s in (1, 2)]) for inner in SYNC_INNER]
    if spec.name in ("read_data", "write_data") and "value" in {sc.name for sc in spec.struct.subcons}:
        return [build(kind, spec.cmd_id, SAMPLE, data_id=d) for d in (1, 5, 8, 36, 51)]
    if spec.name in OPAQUE or (spec.name == "board_power" and kind == "response"):
        return [build(kind, spec.cmd_id, data="0102")]
    return [build(kind, spec.cmd_id, {k: v for k, v in SAMPLE.items() if k != "power"} | {"power": 1})]


EXAMPLES = [pytest.param(raw, id=f"{spec.name}-{kind}-{i}") for (kind, _), spec in REGISTRY.items()
            for i, raw in enumerate(_example(kind, spec))]


def _decoded(raw: bytes) -> Decoded:
    (d,) = decode([Chunk(None, raw)])
    return d


def _decode_cli(cli, tmp_path, *frames: bytes, args=()) -> list[str]:
    path = tmp_path / "frames.bin"
    path.write_bytes(b"".join(frames))
    result = cli("decode", str(path), *args)
    assert result.returncode == 0, result.stderr
    return result.stdout.decode().splitlines()


def test_a_data_monitor_reply_with_no_data_says_so(cli, tmp_path):
    raw = build("response", "data_monitor", SAMPLE, position=NO_DATA_POSITION, turns=0)
    (line,) = _decode_cli(cli, tmp_path, raw)
    assert "no data" in line and "-23592959" not in line and "position" not in line
    assert "voltage=7.400V" in line


def test_wheel_mode_shows_its_direction(cli, tmp_path):
    lines = _decode_cli(cli, tmp_path, build("command", "wheel_mode", SAMPLE, method=0x82),
                        build("command", "wheel_mode", SAMPLE, method=0x02))
    assert "method=turns clockwise speed=300°/s value=2" in lines[0]
    assert "method=turns counterclockwise" in lines[1]


def test_a_sync_names_its_inner_command_even_when_its_records_do_not_parse(cli, tmp_path):
    whole = build("command", "sync", cmd=0x08, length=7, count=3, records=[dict(SAMPLE, servo_id=s) for s in (1, 2, 3)])
    cut = envelope("command", 0x19, bytes((0x08, 7, 3)) + whole[7:7 + 10])  # 3 records announced, 10 bytes given
    lines = _decode_cli(cli, tmp_path, whole, cut)
    assert "sync               single_turn_basic x3: [1] position=90.0°" in lines[0]
    assert "sync               single_turn_basic x3 [malformed:" in lines[1]


def test_vendor_fields_carry_no_documented_unit(cli, tmp_path):
    (line,) = _decode_cli(cli, tmp_path, build("command", "board_power", power=1))
    assert "power=1 [undocumented]" in line  # one byte, not the mW of the documented moves


@pytest.mark.parametrize("raw", EXAMPLES)
def test_every_field_of_the_json_is_in_the_text_line(raw):
    d = _decoded(raw)
    assert not d.malformed
    line = summary(d)
    structural = {"servo_id", "cmd", "length", "count", "records", "data_id"}
    records = d.fields.get("records") or [d.fields]
    for fields in records:
        for name in fields.keys() - structural - ({"value"} if "data_id" in fields else set()):
            assert f"{name}=" in line, (name, line)
    if "data_id" in d.fields:
        assert d.units["data_name"] + ("=" if "value" in d.fields else "") in line
    if "records" in d.fields:
        assert line.startswith(f"{REGISTRY['command', d.fields['cmd']].name} x2: [1]")
    for bad in ("None", "{", "'"):
        assert bad not in line


@pytest.mark.parametrize("raw", EXAMPLES)
def test_hex_names_every_content_byte_and_keeps_its_columns(raw):
    d = _decoded(raw)
    parts = spans(d)
    assert [a for a, _, _ in parts] == [0, *(b for _, b, _ in parts[:-1])] and parts[-1][1] == len(raw)
    for a, b, name in parts[3:-1]:  # header, cmd_id, length ... checksum
        assert name not in ("content", "extra") and b > a, parts
    label_at = 4 + 4 + 2 + 3 * HEX_BYTES + 1
    lines = hexdump(d)
    assert bytes.fromhex("".join(line[10:label_at - 1] for line in lines)) == raw
    for line in lines:
        assert len(line) <= 80, line
        assert len(line) < label_at or (line[label_at - 2] == " " and line[label_at] != " "), line


def test_hex_splits_each_sync_record_and_read_data_answer(cli, tmp_path):
    sync = build("command", "sync", cmd=0x0C, length=13, count=2,  # 2 bytes more per record than 0x0c needs
                 records=[dict(SAMPLE, servo_id=s) for s in (1, 2)])
    answer = build("response", "read_data", servo_id=1, data_id=8, value=0x01020304)
    lines = _decode_cli(cli, tmp_path, sync, answer, args=("-x",))
    assert "    0012  00 00                    record 1 extra" in lines
    assert "    0014  02                       record 2 servo_id" in lines
    assert "    0006  04 03 02 01              value" in lines
    assert not [x for x in lines if x.endswith(" content")]


def test_long_fields_wrap_in_the_hex_column(cli, tmp_path):
    lines = _decode_cli(cli, tmp_path, build("command", "write_user_data", SAMPLE), args=("-x",))
    assert lines[5:9] == ["    0005  ab ab ab ab ab ab ab ab  data"] + [
        f"    {at:04x}  {'ab ' * 7}ab" for at in (13, 21, 29)]


def test_marks_line_up_with_the_info_column(cli):
    result = cli("decode", "captures/misbehaving.pcapng")
    rows = [x for x in result.stdout.decode().splitlines() if " junk " not in x]
    info_at = len("     1    0.000000   0.000000  cmd    1  ") + 19
    assert any("[" == x[info_at] for x in rows) and any(x[info_at].isalpha() for x in rows)
    for line in rows:
        assert len(line) <= info_at or (line[info_at - 1] == " " and line[info_at] != " "), line


@settings(max_examples=300, deadline=None)
@given(key=st.sampled_from(sorted(REGISTRY)), content=st.binary(max_size=40), cut=st.integers(0, 50))
def test_hex_accounts_for_every_byte_of_any_content(key, content, cut):
    kind, cmd_id = key
    raw = envelope(kind, cmd_id, content)
    raw = raw[:max(4, len(raw) - cut)] if cut > 40 else raw  # now and then cut short
    for item in decode([Chunk(None, raw)]):
        lines = hexdump(item)
        assert bytes.fromhex("".join(line[10:34] for line in lines)) == item.frame.raw if isinstance(
            item, Decoded) else item.raw
        assert all(len(line) <= 80 for line in lines)
        summary(item)
