import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true",
                     help="rewrite the expected outputs in captures/expected/ instead of comparing")


@pytest.fixture
def regen(request) -> bool:
    return request.config.getoption("--regen-golden")


def servoshark(*args: str, input: bytes | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """The real command line, in a child process, as a user would run it."""
    return subprocess.run([sys.executable, "-m", "analyzer", *args], input=input, capture_output=True,
                          cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def long_capture(tmp_path_factory):
    """A pcapng of 4200 frames (185 kB): far more than a pipe holds, so a writer into one meets it closed."""
    from analyzer.sources.pcapng import PcapngWriter
    from analyzer.synth import polling

    path = tmp_path_factory.mktemp("long") / "long.pcapng"
    with open(path, "wb") as f:
        w = PcapngWriter(f)
        for chunk in polling(cycles=700):
            w.write(chunk)
    return path


@pytest.fixture
def cli():
    return servoshark


def one_error_line(result) -> str:
    err = result.stderr.decode()
    assert result.returncode == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("servoshark: error: ")
    return lines[0]


def xml_char(c: str) -> bool:
    """Whether XML 1.0 can hold the character at all (its Char production)."""
    n = ord(c)
    return n in (0x9, 0xA, 0xD) or 0x20 <= n <= 0xD7FF or 0xE000 <= n <= 0xFFFD or 0x10000 <= n <= 0x10FFFF


def junit_xml(data: bytes) -> ET.Element:
    """A JUnit document, parsed strictly as a CI server would: UTF-8, every character one XML 1.0 can
    hold (ElementTree alone lets a few through), well formed. Every JUnit test reads its output here."""
    text = data.decode("utf-8")
    bad = sorted({c for c in text if not xml_char(c)})
    assert not bad, f"characters XML 1.0 cannot hold: {bad}"
    assert text.startswith("<?xml "), text[:60]
    return ET.fromstring(data)
