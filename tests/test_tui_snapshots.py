"""SVG snapshots of the main screens (pytest-textual-snapshot). A deliberate change of the
look: `python -m pytest tests/test_tui_snapshots.py --snapshot-update`, then review the SVGs."""
import pytest

from analyzer.sources import open_capture
from analyzer.tui.app import ViewApp

from conftest import ROOT

SIZE = (130, 40)  # fixed: a snapshot is of one terminal size


@pytest.fixture
def app(monkeypatch):
    monkeypatch.chdir(ROOT)  # the capture's name, as shown, is the same on every machine
    return ViewApp(open_capture("captures/misbehaving.pcapng"), clock=False)  # no clock in the view


async def indexed(pilot) -> None:
    while not pilot.app.index.done:
        await pilot.pause(0.05)
    await pilot.pause()


def script(*keys: str):
    async def run_before(pilot) -> None:
        await indexed(pilot)
        await pilot.press(*keys)
        while pilot.app.filter_text and not pilot.app._filter_done():
            await pilot.pause(0.05)
        await pilot.pause()

    return run_before


@pytest.mark.parametrize("name,keys", [
    ("frames", ("j",) * 6),
    ("filtered", ("slash", *"findings contains resp.missing || !checksum_ok", "enter")),
    ("bad_filter", ("slash", *"servo == ", "enter")),
    ("servos", ("G", "2")),
    ("findings", ("3",)),
    ("stats", ("4",)),
    ("help", ("question_mark",)),
])
def test_screen(snap_compare, app, name, keys):
    assert snap_compare(app, terminal_size=SIZE, run_before=script(*keys))
