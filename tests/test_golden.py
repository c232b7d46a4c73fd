"""The bundled captures decode exactly as their reviewed expected outputs say.

`pytest tests/test_golden.py --regen-golden` rewrites the expected files; review the diff.
"""
import json
from pathlib import Path

import pytest

from conftest import ROOT

CAPTURES = ROOT / "captures"
EXPECTED = CAPTURES / "expected"
NAMES = sorted(p.name for p in CAPTURES.iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))
CASES = [("decode", name, fmt, ()) for name in NAMES for fmt in ("text", "jsonl")] + [
    ("decode", "noisy.bin", "text", ("-V", "-x")),
    ("check", "misbehaving.pcapng", "text", ()),
    ("check", "compliant.pcapng", "text", ()),
    ("check", "noisy.bin", "json", ()),
    ("stats", "polling.pcapng", "text", ()),
    ("stats", "noisy.bin", "json", ()),
]


def _expected(command: str, name: str, fmt: str, extra: tuple) -> Path:
    """captures/expected/NAME[.check|.stats][.V.x].txt or .jsonl / .json"""
    suffix = {"text": ".txt", "jsonl": ".jsonl", "json": ".json"}[fmt]
    middle = "" if command == "decode" else f".{command}"
    return EXPECTED / (name + middle + "".join(extra).replace("-", ".") + suffix)


@pytest.mark.parametrize("command,name,fmt,extra", CASES,
                         ids=lambda v: " ".join(v) if isinstance(v, tuple) else v)
def test_output_matches_golden(cli, regen, command, name, fmt, extra):
    result = cli(command, f"captures/{name}", "--format", fmt, *extra)
    assert result.returncode in ((0,) if command != "check" else (0, 1)), result.stderr
    expected = _expected(command, name, fmt, extra)
    if regen:
        EXPECTED.mkdir(exist_ok=True)
        expected.write_bytes(result.stdout)
    assert result.stdout.decode() == expected.read_text()


def test_bundled_captures_cover_every_format():
    from analyzer.sources import open_capture

    assert {open_capture(str(CAPTURES / n)).format for n in NAMES} == {"hex", "pcapng", "raw", "saleae"}


@pytest.mark.parametrize("name", NAMES)
def test_jsonl_accounts_for_every_byte(name):
    """The raw hex of all records, in order, is the capture's bytes."""
    from analyzer.sources import open_capture

    capture = open_capture(str(CAPTURES / name))
    wire = b"".join(c.data for c in capture.chunks)
    lines = (EXPECTED / f"{name}.jsonl").read_text().splitlines()
    records = [r for r in map(json.loads, lines) if r["type"] != "finding"]
    assert bytes.fromhex("".join(r["raw"] for r in records)) == wire
    assert [r["n"] for r in records] == list(range(1, len(records) + 1))
