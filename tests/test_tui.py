"""The TUI driven by a Pilot, key by key, over the bundled captures."""
import asyncio
import os

import pytest
from textual.widgets import Input, Static, Tree

from analyzer.sources import open_capture
from analyzer.tui.app import ConfirmScreen, ViewApp
from analyzer.tui.detail import HexPane
from analyzer.tui.findings import FindingsTree
from analyzer.tui.frame_list import FrameList
from analyzer.tui.help import HelpScreen
from analyzer.tui.servos import ServosTable
from analyzer.tui.stats_view import StatsView

from conftest import ROOT

CAPTURES = ROOT / "captures"
SIZE = (150, 45)


def run(name: str, script, size=SIZE):
    """Open captures/NAME in the app, wait until it is indexed, and run `script(app, pilot)`."""

    async def go():
        app = ViewApp(open_capture(str(CAPTURES / name)), clock=False)
        async with app.run_test(size=size) as pilot:
            for _ in range(100):
                if app.index.done:
                    break
                await pilot.pause(0.05)
            await pilot.pause()
            await script(app, pilot)
        return app

    return asyncio.run(go())


async def filter_by(pilot, text: str) -> None:
    """/, the filter typed key by key, Enter."""
    await pilot.press("slash", *text, "enter")


async def filtered(app, pilot) -> None:
    """Wait for the filter worker to have looked at every record."""
    for _ in range(100):
        if app._filter_done():
            break
        await pilot.pause(0.05)
    await pilot.pause()


def label(app) -> str:
    return str(app.query_one("#fields", Tree).root.label)


def test_open_shows_every_record_and_the_first_frame_selected():
    async def script(app, pilot):
        assert len(app.frame_list.shown) == app.index.count == 62
        assert app.frame_list.painted and app.first_paint_s is not None
        assert label(app).startswith("Frame 1: 6 bytes, command ping")
        line = app.frame_list.render_line(4).text
        assert line.split()[:5] == ["5", "0.015000", "✖", "cmd", "all"] and "[param.servo_id]" in line

    run("misbehaving.pcapng", script)


def test_select_moves_the_detail_and_r_jumps_to_the_answer_and_back():
    async def script(app, pilot):
        await pilot.press("j", "j", "j", "j", "j", "j", "j", "j", "j", "j")
        assert label(app).startswith("Frame 11:")
        assert app.frame_list.partner == 11  # record 12 answers it: marked
        await pilot.press("r")
        assert label(app).startswith("Frame 12: ") and app.frame_list.cursor == 11
        await pilot.press("r")
        assert label(app).startswith("Frame 11:")
        await pilot.press("G")
        assert app.frame_list.cursor == 61
        await pilot.press("g")
        assert app.frame_list.cursor == 0
        await pilot.press("pagedown")
        assert app.frame_list.cursor > 10

    run("misbehaving.pcapng", script)


def test_a_click_selects_the_row_under_it():
    async def script(app, pilot):
        fl = app.frame_list
        await pilot.click(FrameList, offset=(10, 6))
        assert fl.cursor == 6 and label(app).startswith("Frame 7:")

    run("misbehaving.pcapng", script)


def test_the_field_under_the_tree_cursor_is_lit_in_the_hex():
    async def script(app, pilot):
        app.frame_list.cursor_to(60)  # frame 61: a data monitor's answer, every field in its place
        await pilot.pause()
        tree = app.query_one("#fields", Tree)
        tree.focus()
        await pilot.pause()
        lines = [str(tree.get_node_at_line(k).label) for k in range(tree.last_line + 1)]
        k = next(k for k, s in enumerate(lines) if s.startswith("current"))
        tree.move_cursor_to_line(k)
        await pilot.pause()
        # 05 1c | 16 | 0f | servo_id | voltage u16 | current u16
        assert tree.get_node_at_line(k).data == (7, 9)
        assert app.query_one(HexPane).lit == app.index.raw(60)[7:9]

    run("misbehaving.pcapng", script)


def test_filter_keeps_what_decode_Y_keeps_and_says_how_many():
    async def script(app, pilot):
        await filter_by(pilot, "servo == 2 || findings contains resp.missing")
        await filtered(app, pilot)
        await pilot.pause()
        fl = app.frame_list
        assert [fl.shown.record(k) + 1 for k in range(len(fl.shown))] == [10, 29, 30, 34, 35, 42, 60, 61]
        assert str(app.query_one("#filter-status").render()) == "8 of 62 match"
        assert app.focused is fl and label(app).startswith("Frame 10:")
        await pilot.press("escape")  # clears the filter, keeps the selected frame
        assert len(fl.shown) == 62 and label(app).startswith("Frame 10:")

    run("misbehaving.pcapng", script)


def test_a_bad_filter_is_shown_at_its_column_and_changes_nothing():
    async def script(app, pilot):
        await filter_by(pilot, "servo == ")
        status = str(app.query_one("#filter-status").render())
        assert status == " " * 8 + "^ expected a value after '==' (column 9)"
        assert len(app.frame_list.shown) == 62 and isinstance(app.focused, Input)

    run("misbehaving.pcapng", script)


def test_n_and_N_go_from_finding_to_finding():
    async def script(app, pilot):
        await pilot.press("n")
        assert label(app).startswith("Frame 3:")  # config.changed
        await pilot.press("n")
        assert label(app).startswith("Frame 5:")
        await pilot.press("N")
        assert label(app).startswith("Frame 3:")

    run("misbehaving.pcapng", script)


def test_tabs_show_servos_findings_and_stats_as_of_the_selected_frame(cli):
    stats_text = cli("stats", "captures/misbehaving.pcapng").stdout.decode()

    async def script(app, pilot):
        await pilot.press("2")
        table = app.query_one(ServosTable)
        assert app.focused is table and table.row_count == 1  # only servo 1 so far: frame 1 is selected
        await pilot.press("1", "G", "2")
        assert table.row_count == 3
        cells = table.get_row("2")
        assert cells[6] == "stall" and cells[2] == "0.0°"  # the last data monitor's answer
        await pilot.press("4")
        text = str(app.query_one(StatsView).query_one("#stats-text").render())
        assert text == stats_text.replace("captures/misbehaving.pcapng", app.capture.name)
        await pilot.press("3")
        tree = app.query_one(FindingsTree)
        assert [str(n.label).split(" ")[0] for n in tree.root.children][:2] == ["frame.checksum", "frame.length"]

    run("misbehaving.pcapng", script)


def test_enter_on_a_finding_jumps_to_its_frame():
    async def script(app, pilot):
        await pilot.press("3")
        tree = app.query_one(FindingsTree)
        rules = [str(n.label).split(" ")[0] for n in tree.root.children]
        await pilot.press(*["down"] * rules.index("resp.missing"), "enter", "down", "enter")
        await pilot.pause()
        assert app.query_one("TabbedContent").active == "frames"
        assert label(app).startswith("Frame 42:")

    run("misbehaving.pcapng", script)


def test_enter_on_a_servo_filters_the_list_to_it():
    async def script(app, pilot):
        await pilot.press("G", "2", "down", "enter")  # servo 2
        await filtered(app, pilot)
        fl = app.frame_list
        assert app.filter_text == "servo == 2" and app.query_one("TabbedContent").active == "frames"
        assert {app.index.event(fl.shown.record(k)).item.servo for k in range(len(fl.shown))} == {2}

    run("misbehaving.pcapng", script)


def test_w_writes_the_frames_shown_to_a_pcapng(tmp_path):
    out = tmp_path / "kept.pcapng"

    async def script(app, pilot):
        await filter_by(pilot, "servo == 3")
        await filtered(app, pilot)
        await pilot.press("w")
        await pilot.pause()
        field = app.screen.query_one("#write-path", Input)
        assert field.value == "misbehaving-filtered.pcapng"
        field.value = str(out)
        await pilot.press("enter")
        for _ in range(50):
            writers = [w for w in app.workers if w.name == "write"]
            if writers and all(w.is_finished for w in writers):
                break
            await pilot.pause(0.05)
        fl = app.frame_list
        kept.extend(app.index.raw(fl.shown.record(k)) for k in range(len(fl.shown)))

    kept: list[bytes] = []
    run("misbehaving.pcapng", script)
    capture = open_capture(str(out))
    assert capture.format == "pcapng" and len(kept) == 11
    assert [c.data for c in capture.chunks] == kept


async def write_to(app, pilot, path) -> None:
    """w, the path, Enter; then wait for a write under way to end."""
    await pilot.press("w")
    await pilot.pause()
    app.screen.query_one("#write-path", Input).value = str(path)
    await pilot.press("enter")
    await written(app, pilot)


async def written(app, pilot) -> None:
    for _ in range(50):
        if all(w.is_finished for w in app.workers if w.name == "write"):
            break
        await pilot.pause(0.05)
    await pilot.pause()


def test_w_never_writes_over_the_capture_being_viewed(tmp_path):
    viewed = tmp_path / "viewed.pcapng"
    viewed.write_bytes((CAPTURES / "misbehaving.pcapng").read_bytes())
    os.link(viewed, tmp_path / "other-name.pcapng")
    said: list[str] = []

    async def script(app, pilot):
        for path in (viewed, tmp_path / "other-name.pcapng"):
            await write_to(app, pilot, path)
            assert not isinstance(app.screen, ConfirmScreen)  # refused, not asked
        said.extend(n.message for n in app._notifications)

    run(str(viewed), script)
    assert viewed.read_bytes() == (CAPTURES / "misbehaving.pcapng").read_bytes()
    assert said == [f"{viewed} is the capture being read: write to another file",
                    f"{tmp_path / 'other-name.pcapng'} is the capture being read: write to another file"]


def test_w_asks_before_writing_over_a_file(tmp_path):
    out = tmp_path / "there.pcapng"
    out.write_bytes(b"kept")

    async def script(app, pilot):
        await write_to(app, pilot, out)
        assert isinstance(app.screen, ConfirmScreen)
        assert f"{out} exists: write over it?" in str(app.screen.query_one("#confirm", Static).render())
        await pilot.press("n")
        await written(app, pilot)
        assert out.read_bytes() == b"kept" and not isinstance(app.screen, ConfirmScreen)
        await write_to(app, pilot, out)
        await pilot.press("y")
        await written(app, pilot)

    run("misbehaving.pcapng", script)
    assert open_capture(str(out)).format == "pcapng"


def test_help_lists_every_binding_with_its_description():
    async def script(app, pilot):
        await pilot.press("question_mark")
        await pilot.pause()
        assert isinstance(app.screen, HelpScreen)
        for owner in (ViewApp, FrameList, ServosTable):
            for b in owner.BINDINGS:
                assert b.description and b.description in app.screen.text
        await pilot.press("escape")
        assert not isinstance(app.screen, HelpScreen)
        assert app.frame_list.render_line(0).text.split()[0] == "1"

    run("misbehaving.pcapng", script)


@pytest.mark.parametrize("name", ["noisy.bin", "document-examples.txt", "logic2.csv", "compliant.pcapng",
                                  "polling.pcapng"])
def test_every_bundled_capture_opens_and_every_record_renders(name):
    async def script(app, pilot):
        fl = app.frame_list
        for k in range(len(fl.shown)):
            fl.cursor_to(k)
            await pilot.pause()
            assert label(app).split(":")[0].split()[-1] == str(k + 1)
        assert app.index.count == len(fl.shown) > 0

    run(name, script)


def test_q_quits():
    async def script(app, pilot):
        await pilot.press("q")
        await pilot.pause()
        assert not app.is_running

    run("polling.pcapng", script)


def test_rates_count_frames_per_second_bus_load_and_errors():
    from analyzer.index import FrameIndex
    from analyzer.model import Decoded
    from analyzer.pipeline import decode
    from analyzer.synth import polling
    from analyzer.tui.status import Rates

    index = FrameIndex()
    items = [x for x in decode(index.tee(polling((0, 1), 50))) if isinstance(x, Decoded)]
    rates = Rates(index, 115200)
    for d in items[:100]:
        index.add(d)
    rates.update(0.0)
    for d in items[100:]:
        index.add(d)
    fps, load = rates.update(0.5)
    assert fps == 200.0 * (len(items) - 100) / 100
    assert load == pytest.approx(100 * sum(len(d.frame.raw) for d in items[100:]) * 10 / (0.5 * 115200))
    assert rates.errors == 0


def test_view_without_a_terminal_is_one_error_line(cli):
    from conftest import one_error_line

    line = one_error_line(cli("view", "captures/polling.pcapng"))
    assert "view needs a terminal" in line


def test_view_Y_with_a_bad_filter_is_one_error_line(cli):
    from conftest import one_error_line

    assert "bad filter at column 9" in one_error_line(cli("view", "-Y", "servo ==", "captures/polling.pcapng"))


def test_G_and_filtering_work_while_the_capture_is_still_being_indexed():
    """The capture's second half is held back until the test lets it go: the index is half built."""
    import threading

    from analyzer.model import ESTIMATED
    from analyzer.sources import Capture
    from analyzer.synth import polling

    chunks = list(polling((0, 1, 2, 3), 500))  # 4,000 frames
    go_on = threading.Event()

    def held_back():
        yield from chunks[:2000]
        go_on.wait(10)
        yield from chunks[2000:]

    async def go():
        app = ViewApp(Capture("held", "pcapng", ESTIMATED, held_back()), clock=False)
        async with app.run_test(size=SIZE) as pilot:
            fl = app.frame_list
            while app.index.count < 1990:
                await pilot.pause(0.05)
            await pilot.press("G")
            await pilot.pause(0.3)
            assert not app.index.done and "indexing" in str(app.status_bar.render())
            assert fl.follow and fl.cursor == len(fl.shown) - 1 >= 1990
            await filter_by(pilot, "servo == 3 && dir == response")
            while fl.shown.seen < app.index.analysed:
                await pilot.pause(0.05)
            await pilot.pause(0.2)
            assert 240 <= len(fl.shown) <= 250 and not app._filter_done()  # what is indexed so far
            assert "filtering" in str(app.filter_bar._status.render())
            go_on.set()
            while not app._filter_done():
                await pilot.pause(0.05)
            await pilot.pause()
            assert len(fl.shown) == 500 and fl.follow and fl.selected == fl.shown.record(499)
            assert str(app.filter_bar._status.render()) == "500 of 4,000 match"

    asyncio.run(go())


def test_a_servo_whose_fixed_answer_did_not_come_is_offline_until_it_answers_again():
    async def script(app, pilot):
        table = app.servos
        app.frame_list.cursor_to(49)  # after frame 42's read to servo 2 went unanswered
        await pilot.press("2")
        assert table.get_row("2")[1] == "offline"
        await pilot.press("1")
        app.frame_list.cursor_to(60)  # frame 61: servo 2 answers a data monitor
        await pilot.press("2")
        assert table.get_row("2")[1] == "online"

    run("misbehaving.pcapng", script)


def _empty_pcapng(path):
    from analyzer.sources.pcapng import PcapngWriter

    with open(path, "wb") as f:
        PcapngWriter(f, ["ttyUSB0"])
    return str(path)


def _n_on_an_empty_list(source: str, filter_text: str | None = None) -> None:
    async def go():
        app = ViewApp(open_capture(source), clock=False)
        try:
            async with app.run_test(size=SIZE) as pilot:
                await pilot.pause(0.2)
                if filter_text:
                    await filter_by(pilot, filter_text)
                    await filtered(app, pilot)
                assert len(app.frame_list.shown) == 0
                await pilot.press("n", "N", "n")
                for _ in range(250):  # a busy machine may take a while to show both
                    await pilot.pause(0.02)
                    said = [n.message for n in app._notifications]
                    if "no further finding" in said and "no finding before this one" in said:
                        break
                assert app.is_running and app.crash is None
                assert "no further finding" in said and "no finding before this one" in said
        finally:
            app.stop()

    asyncio.run(go())


def test_n_and_N_on_an_empty_capture_say_there_is_no_finding(tmp_path):
    _n_on_an_empty_list(_empty_pcapng(tmp_path / "empty.pcapng"))


def test_n_and_N_when_the_filter_matches_nothing_say_there_is_no_finding():
    _n_on_an_empty_list(str(CAPTURES / "misbehaving.pcapng"), "servo == 200")


def test_n_and_N_on_a_quiet_live_port_say_there_is_no_finding():
    from livebus import pty

    with pty() as p:
        _n_on_an_empty_list(p.path)


def test_an_uncaught_exception_ends_the_view_and_is_kept_for_its_one_line():
    async def go():
        app = ViewApp(open_capture(str(CAPTURES / "polling.pcapng")), clock=False)
        with pytest.raises(ZeroDivisionError):  # Pilot raises it again at the end
            async with app.run_test(size=SIZE) as pilot:
                app.call_later(lambda: 1 // 0)  # a bug in a handler
                await pilot.pause(0.2)
        return app

    app = asyncio.run(go())
    assert isinstance(app.crash, ZeroDivisionError) and app.return_code == 1
    assert not app._exit_renderables  # no traceback of Textual's on the terminal: view prints one line


def test_an_exception_in_a_worker_ends_the_view_too():
    from textual.worker import WorkerFailed

    async def go():
        app = ViewApp(open_capture(str(CAPTURES / "polling.pcapng")), clock=False)
        with pytest.raises(WorkerFailed):  # Pilot raises it again at the end
            async with app.run_test(size=SIZE) as pilot:
                app.apply_filter("x", lambda r: 1 // 0)  # a filter worker whose test fails
                for _ in range(100):
                    if app.crash is not None:
                        break
                    await pilot.pause(0.05)
        return app

    app = asyncio.run(go())
    assert isinstance(app.crash, ZeroDivisionError) and app.return_code == 1


def test_view_Y_starts_with_the_filter_in_the_bar_and_applied():
    async def script(app, pilot):
        await filtered(app, pilot)
        assert app.filter_bar.input.value == "findings contains resp.missing"
        assert [app.frame_list.shown.record(k) for k in range(len(app.frame_list.shown))] == [41]

    async def go():
        from analyzer.filters import compile_filter

        text = "findings contains resp.missing"
        app = ViewApp(open_capture(str(CAPTURES / "misbehaving.pcapng")), clock=False,
                      display_filter=(text, compile_filter(text)))
        async with app.run_test(size=SIZE) as pilot:
            await script(app, pilot)

    asyncio.run(go())
