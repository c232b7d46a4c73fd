"""The generated Wireshark dissector, read by Debian's tshark: the same records and fields as
servoshark's own JSON lines, frame by frame, on the golden pcapngs and on pcapngs written
one block per record (`decode -w`), cut at arbitrary points (reassembly) and as upper-PDU."""
from __future__ import annotations

import io
import json
import random
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from analyzer.model import Chunk
from analyzer.output.lua import filter_name, generate
from analyzer.sources.pcapng import LINKTYPE_WIRESHARK_UPPER_PDU, PcapngWriter
from dissectors import field_names

from conftest import ROOT, one_error_line

needs_tshark = pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark is not installed")

CAPTURES = ROOT / "captures"
GOLDEN_PCAPNGS = sorted(CAPTURES.glob("*.pcapng"))


@pytest.fixture(scope="module")
def plugin(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("lua") / "servoshark.lua"
    path.write_text(generate())
    return path


def _tshark(plugin: Path, capture: Path, *args: str) -> str:
    result = subprocess.run(["tshark", "-2", "-X", f"lua_script:{plugin}", "-r", str(capture), *args],
                            capture_output=True, timeout=120)
    assert result.returncode == 0, result.stderr.decode()
    assert b"Lua Error" not in result.stdout + result.stderr, result.stdout.decode()[-2000:]
    return result.stdout.decode()


def _flat(node, out: dict) -> dict:
    """Every field under a tshark JSON node, by name, as lists of their values (subtrees too)."""
    for key, value in node.items():
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, dict):
                _flat(v, out)
            else:
                out.setdefault(key, []).append(v)
    return out


def _wireshark_records(plugin: Path, capture: Path) -> tuple[int, dict[int, dict], dict[int, str]]:
    """(packets, record number -> its fields, record number -> the Info column of its packet)."""
    packets = json.loads(_tshark(plugin, capture, "-T", "json", "-e", "_ws.col.Info", "-e", "frame.number")
                         or "[]")
    full = json.loads(_tshark(plugin, capture, "-T", "json", "--no-duplicate-keys") or "[]")
    records, infos = {}, {}
    for brief, packet in zip(packets, full, strict=True):
        layer = packet["_source"]["layers"].get("servoshark", [])
        for node in layer if isinstance(layer, list) else [layer]:
            flat = _flat(node, {})
            if "servoshark.n" not in flat:  # bytes of a record that ends in a later packet
                assert int(flat["servoshark.reassembled_in"][0]) > int(brief["_source"]["layers"]["frame.number"][0])
                continue
            n = int(flat["servoshark.n"][0])
            records[n] = flat
            infos[n] = brief["_source"]["layers"]["_ws.col.Info"][0]
    return len(full), records, infos


def _servoshark(capture: Path) -> list[dict]:
    result = subprocess.run([sys.executable, "-m", "analyzer", "decode", str(capture), "--format", "jsonl"],
                            capture_output=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr.decode()
    return [r for r in map(json.loads, result.stdout.decode().splitlines()) if r["type"] != "finding"]


def _one(flat: dict, name: str):
    values = flat.get(name)
    return None if values is None else values[0]


def _assert_agree(plugin: Path, capture: Path) -> int:
    """servoshark's records and the dissector's agree, record by record; returns how many."""
    ours = _servoshark(capture)
    _, theirs, infos = _wireshark_records(plugin, capture)
    assert sorted(theirs) == [r["n"] for r in ours]
    for r in ours:
        w = theirs[r["n"]]
        if r["type"] == "junk":
            assert _one(w, "servoshark.reason") == r["reason"], r
            assert _one(w, "servoshark.junk").replace(":", "") == r["raw"], r
            assert "servoshark.bus.junk" in w
            continue
        assert int(_one(w, "servoshark.cmd_id"), 16) == r["cmd_id"], r
        assert _one(w, "servoshark.cmd") == r["cmd"]
        assert r["cmd"] in infos[r["n"]], (r, infos[r["n"]])
        assert _one(w, "servoshark.dir") == r["dir"]
        assert (_one(w, "servoshark.servo") is None) == (r["servo"] is None) or r["cmd"] == "sync", r
        if r["servo"] is not None:
            assert int(_one(w, "servoshark.servo")) == r["servo"]
        if r["truncated"]:
            assert _one(w, "servoshark.truncated") == "1" and "servoshark.checksum_ok" not in w, r
            assert "servoshark.frame.truncated" in w
            continue
        assert _one(w, "servoshark.checksum_ok") == ("1" if r["checksum_ok"] else "0"), r
        assert ("servoshark.frame.checksum" in w) == (not r["checksum_ok"])
        assert ("servoshark.malformed" in w) == (r["malformed"] is not None), (r, w.get("servoshark.malformed"))
        _assert_fields(w, r["fields"], r["units"])
    return len(ours)


def _assert_fields(w: dict, fields: dict, units: dict) -> None:
    records = fields.get("records") if isinstance(fields.get("records"), list) else []
    flat_fields: dict[str, list] = {}
    for source in (fields, *records):
        for name, value in source.items():
            if name != "records":
                flat_fields.setdefault(name, []).append(value)
    for name, values in flat_fields.items():
        got = w.get(filter_name(name), [])
        if isinstance(values[0], str):  # bytes, as hex
            assert [g.replace(":", "") for g in got] == values, name
        else:
            assert [int(g, 0) for g in got] == values, (name, got, values)
    flat_units: dict[str, list] = {}
    for source in (units, *units.get("records", ())):
        for key, value in source.items():
            if key != "records":
                flat_units.setdefault(key, []).extend(value if isinstance(value, list) else [value])
    for key, values in flat_units.items():
        values = [v for v in values if v is not None]
        got = w.get(f"servoshark.{key}", [])
        assert len(got) == len(values), (key, got, values)
        for g, v in zip(got, values, strict=True):
            if isinstance(v, bool):
                assert g == ("1" if v else "0"), key
            elif isinstance(v, (int, float)):
                assert float(g) == pytest.approx(v, abs=0.011), key
            else:
                assert g == v, key


def test_every_filter_name_is_a_wireshark_field(plugin):
    text = plugin.read_text()
    for name in field_names() - {"records"}:
        assert f'"{filter_name(name)}"' in text, name
    for name in ("servoshark.cmd_id", "servoshark.servo_id", "servoshark.position", "servoshark.checksum",
                 "servoshark.checksum_ok", "servoshark.fields.cmd", "servoshark.status.stall"):
        assert f'"{name}"' in text


@needs_tshark
@pytest.mark.parametrize("capture", GOLDEN_PCAPNGS, ids=lambda p: p.name)
def test_golden_pcapngs_agree_frame_by_frame(plugin, capture):
    packets, _, _ = _wireshark_records(plugin, capture)
    blocks = subprocess.run(["capinfos", "-c", "-M", str(capture)], capture_output=True, text=True).stdout
    assert f"Number of packets:   {packets}" in blocks
    assert _assert_agree(plugin, capture) > 50


@needs_tshark
@pytest.mark.parametrize("source", ["noisy.bin", "document-examples.txt", "logic2.csv", "misbehaving.pcapng"])
def test_one_block_per_record_agrees(plugin, source, tmp_path, cli):
    out = tmp_path / "frames.pcapng"
    result = cli("decode", str(CAPTURES / source), "-w", str(out))
    assert result.returncode == 0, result.stderr.decode()
    n = _assert_agree(plugin, out)
    packets, _, _ = _wireshark_records(plugin, out)
    assert packets == n  # one block per record: a row per frame


def _stream(name: str) -> bytes:
    """The bytes of a capture, in order: every record's."""
    result = subprocess.run([sys.executable, "-m", "analyzer", "decode", str(CAPTURES / name), "--format", "jsonl"],
                            capture_output=True, cwd=ROOT, timeout=120)
    return b"".join(bytes.fromhex(r["raw"]) for r in map(json.loads, result.stdout.decode().splitlines())
                    if r["type"] != "finding")


def _cut(data: bytes, seed: int, linktype: int | None = None) -> bytes:
    rng = random.Random(seed)
    out = io.BytesIO()
    writer = PcapngWriter(out, ("bus",), **({"linktype": linktype} if linktype else {}))
    pos, t = 0, 1_700_000_000_000_000_000
    while pos < len(data):
        size = rng.choice((1, 2, 3, 5, 8, 13, 40))
        block = data[pos:pos + size]
        if linktype == LINKTYPE_WIRESHARK_UPPER_PDU:
            name = b"servoshark"
            block = struct.pack(">HH", 12, len(name)) + name + struct.pack(">HH", 0, 0) + block
        writer.write(Chunk(t, block))
        pos += size
        t += 1_000_000
    return out.getvalue()


@needs_tshark
# One random cut per capture in the default run; the other two with -m slow.
@pytest.mark.parametrize("seed", [1, pytest.param(2, marks=pytest.mark.slow), pytest.param(3, marks=pytest.mark.slow)])
@pytest.mark.parametrize("source", ["noisy.bin", "misbehaving.pcapng", "compliant.pcapng"])
def test_frames_cut_across_blocks_are_reassembled(plugin, source, seed, tmp_path):
    path = tmp_path / "cut.pcapng"
    path.write_bytes(_cut(_stream(source), seed))
    n = _assert_agree(plugin, path)
    _, records, _ = _wireshark_records(plugin, path)
    assert n == len(records) and n > 10


@needs_tshark
def test_upper_pdu_packets_reach_the_dissector_by_its_name(plugin, tmp_path):
    path = tmp_path / "upper.pcapng"
    path.write_bytes(_cut(_stream("noisy.bin"), 4, LINKTYPE_WIRESHARK_UPPER_PDU))
    assert _assert_agree(plugin, path) > 10


@needs_tshark
def test_a_bad_checksum_is_expert_info_and_marked_in_info(plugin, tmp_path, cli):
    out = tmp_path / "frames.pcapng"
    cli("decode", str(CAPTURES / "noisy.bin"), "-Y", "checksum_ok == false", "-w", str(out))
    text = _tshark(plugin, out, "-T", "fields", "-e", "_ws.expert.message", "-e", "_ws.col.Info")
    rows = [line.split("\t") for line in text.splitlines()]
    assert rows and all("the bytes sum to" in r[0] and "read_position [bad checksum]" in r[1] for r in rows)


@needs_tshark
def test_install_writes_into_the_personal_plugin_folder_that_tshark_loads(cli, tmp_path):
    result = subprocess.run([sys.executable, "-m", "analyzer", "wireshark", "install"], capture_output=True, cwd=ROOT,
                            env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert result.returncode == 0, result.stderr.decode()
    path = tmp_path / ".local" / "lib" / "wireshark" / "plugins" / "servoshark.lua"
    assert str(path) in result.stdout.decode()
    rows = subprocess.run(["tshark", "-2", "-r", str(CAPTURES / "polling.pcapng"), "-T", "fields",
                           "-e", "servoshark.cmd", "-e", "servoshark.position_deg"],
                          capture_output=True, text=True, env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
    lines = rows.stdout.splitlines()
    assert lines[1] == "data_monitor\t-61.5"
    other = tmp_path / "elsewhere"
    assert cli("wireshark", "install", "--dir", str(other)).returncode == 0
    assert (other / "servoshark.lua").read_text() == path.read_text() == cli("wireshark", "print").stdout.decode()


def test_install_into_a_place_that_cannot_be_written_is_one_error_line(cli, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    line = one_error_line(cli("wireshark", "install", "--dir", str(blocker / "plugins")))
    assert line.endswith(f"{blocker}: not a directory")  # the file in the way is named


def test_a_layout_check_without_a_lua_twin_is_refused(monkeypatch):
    """A consistency check the Lua side does not have stops the generator, rather than drift."""
    import analyzer.output.lua as lua

    monkeypatch.setattr(lua, "_CHECKS", {"_value_width": "data_width"})
    with pytest.raises(KeyError, match="_sync_check"):
        lua.generate()
