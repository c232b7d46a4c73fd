import subprocess
import sys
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
