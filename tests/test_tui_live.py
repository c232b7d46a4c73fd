"""The TUI on a live virtual bus (Pilot), and the real `servoshark view` and `demo` in tmux."""
import asyncio
import shutil
import subprocess
import sys
import time
import uuid

import pytest

from analyzer.sim.bus import Bus
from analyzer.sim.master import ScriptedMaster
from analyzer.sim.servo import SimServo
from analyzer.sources import open_capture
from analyzer.tui.app import ViewApp

from conftest import ROOT


async def until(pilot, test, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not test():
        assert time.monotonic() < end, "timed out"
        await pilot.pause(0.05)


def test_live_follows_the_tail_pauses_on_scroll_up_and_end_resumes():
    bus = Bus([SimServo(0, seed=1), SimServo(1, seed=2)], seed=3).start()
    master = ScriptedMaster(bus.master.path, "motion+polling", [0, 1], interval_ns=7_000_000, seed=0).start()
    capture = open_capture(bus.sniffer.path)
    live = capture.live

    async def go():
        app = ViewApp(capture, clock=False)
        async with app.run_test(size=(150, 45)) as pilot:
            fl = app.frame_list
            await until(pilot, lambda: app.index.count > 40)
            await pilot.pause(0.2)
            assert fl.follow and fl.cursor >= len(fl.shown) - 30  # at the tail, give or take a refresh
            await pilot.press("up")
            assert not fl.follow
            held, count = fl.cursor, app.index.count
            await until(pilot, lambda: app.index.count > count + 20)
            await pilot.pause(0.2)
            assert fl.cursor == held and not fl.follow  # the list grew under a paused cursor
            assert "paused (End resumes)" in str(app.status_bar.render())
            await pilot.press("end")
            count = app.index.count
            await until(pilot, lambda: app.index.count > count + 10)
            await pilot.pause(0.2)
            assert fl.follow and fl.cursor > held + 20
            app.filter_bar.input.value = "dir == response"  # typed key by key in test_tui
            await pilot.press("slash", "enter")  # live, a filter keeps up with the bus
            status = lambda: str(app.status_bar.render())  # noqa: E731
            await until(pilot, lambda: app._filter_done() and len(fl.shown) > 10)
            await until(pilot, lambda: " match" in status() and "filtering" not in status())  # at the next tick
            assert fl.follow and app.index.event(fl.selected).item.frame.kind == "response"
            await pilot.press("escape")
            await pilot.press("4")  # the stats count on while the tab is open
            text = lambda: str(app.stats_view.query_one("#stats-text").render())  # noqa: E731
            first = text()
            await until(pilot, lambda: text() != first and "frames" in text())
            await pilot.press("3")  # and the findings, with what was opened kept open
            tree = app.findings
            await until(pilot, lambda: tree.shown > 0)
            await pilot.press("enter")
            opened, shown = tree.root.children[0].data, tree.shown
            await until(pilot, lambda: tree.shown > shown, timeout=30)  # the bus's next finding
            assert next(n for n in tree.root.children if n.data == opened).is_expanded
            await pilot.press("q")
        return app

    try:
        app = asyncio.run(go())
    finally:
        master.stop()
        bus.close()
    assert app.index.analysed > 60
    assert all(not p.is_open for p in live.ports)  # quitting closed the port
    assert not any(t.is_alive() for t in live._threads)


# -- the real program in a real terminal ------------------------------------------
tmux = pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (.ci/run installs it)")


class Tmux:
    def __init__(self, command: str, width: int = 150, height: int = 45):
        self.name = f"servoshark-test-{uuid.uuid4().hex[:8]}"
        # The program starts once the pane has its size, and reads it from the pane, not from
        # COLUMNS/LINES the test run may have set.
        shell = (f"unset COLUMNS LINES; while [ \"$(stty size)\" != '{height} {width}' ]; do sleep 0.05; done; "
                 f"cd {ROOT} && {sys.executable} -m analyzer {command}; echo EXIT $?; sleep 30")
        new = ["tmux", "new-session", "-d", "-s", self.name, "-x", str(width), "-y", str(height), shell]
        for _attempt in range(3):  # a server still exiting after the last session refuses the first try
            if subprocess.run(new, capture_output=True).returncode == 0:
                break
            time.sleep(0.2)
        else:
            subprocess.run(new, check=True)
        # The size of the window, not of whichever client is attached to the server.
        subprocess.run(["tmux", "set-option", "-t", self.name, "window-size", "manual"], capture_output=True)
        subprocess.run(["tmux", "resize-window", "-t", self.name, "-x", str(width), "-y", str(height)], check=True)

    def size(self) -> str:
        return subprocess.run(["tmux", "display", "-p", "-t", self.name, "#{window_width}x#{window_height}"],
                              capture_output=True, text=True).stdout.strip()

    def screen(self) -> str:
        return subprocess.run(["tmux", "capture-pane", "-p", "-t", self.name], capture_output=True, text=True,
                              check=True).stdout

    def keys(self, *keys: str) -> None:
        subprocess.run(["tmux", "send-keys", "-t", self.name, *keys], check=True)

    def wait_for(self, text: str, timeout: float = 20.0) -> str:
        return self.wait_until(lambda screen: text in screen, f"{text!r} never appeared", timeout)

    def wait_until(self, test, what: str, timeout: float = 20.0) -> str:
        """The first screen `test` holds for: the status line and the list may be painted apart."""
        end = time.monotonic() + timeout
        while True:
            screen = self.screen()
            if test(screen):
                return screen
            assert time.monotonic() < end, f"{what} on ({self.size()}):\n{screen}"
            time.sleep(0.1)

    def pids(self) -> list[int]:
        """The processes running in the session's pane (the shell's children)."""
        out = subprocess.run(["tmux", "list-panes", "-t", self.name, "-F", "#{pane_pid}"], capture_output=True,
                             text=True).stdout.split()
        if not out:
            return []
        kids = subprocess.run(["pgrep", "-P", out[0]], capture_output=True, text=True).stdout.split()
        return [int(k) for k in kids]

    def quit(self, code: int = 0) -> str:
        """q, and the screen once the program has exited with `code`."""
        self.keys("q")
        return self.wait_for(f"EXIT {code}")

    def close(self) -> None:
        subprocess.run(["tmux", "kill-session", "-t", self.name], capture_output=True)


@tmux
def test_view_in_a_terminal_filters_with_slash_and_quits_with_q():
    t = Tmux("view captures/misbehaving.pcapng")
    try:
        t.wait_for("62 records")
        screen = t.wait_for("[bad checksum]")
        assert "     7 " in screen
        t.keys("/")
        t.wait_for("Enter applies the filter")
        t.keys("findings contains resp.missing", "Enter")
        t.wait_for("1 of 62 match")
        rows = lambda screen: [line for line in screen.splitlines() if line[:7].strip().isdigit()]  # noqa: E731
        screen = t.wait_until(lambda screen: len(rows(screen)) == 1, "the list never showed the one match")
        row, = rows(screen)
        assert row.split()[0] == "42" and "[resp.missing]" in row
        t.wait_for("Frame 42:")  # its detail, once the list has told it
        t.quit()
    finally:
        t.close()


@tmux
def test_demo_in_a_terminal_shows_the_bus_live_and_leaves_nothing_running_after_q():
    t = Tmux("demo --seed 1")
    try:
        screen = t.wait_for("live, following")
        assert "frames/s" in screen
        t.wait_for("data_monitor")
        before = t.pids()
        assert before  # the demo is running in the pane
        screen = t.quit()
        assert "servoshark: bus:" in screen  # the demo's summary: the bus was taken down
        time.sleep(0.3)
        alive = [p for p in before if subprocess.run(["kill", "-0", str(p)], capture_output=True).returncode == 0]
        assert all(p in t.pids() for p in alive)  # only the pane's `sleep` remains
        assert not [p for p in t.pids() if "analyzer" in open(f"/proc/{p}/cmdline").read()]
    finally:
        t.close()


@tmux
def test_view_of_a_live_port_follows_an_acknowledged_baud_change():
    from dissectors import build

    from livebus import pty

    change = (build("command", "write_data", servo_id=1, data_id=36, value=8)
              + build("response", "write_data", servo_id=1, data_id=36, result=1))
    with pty() as p:
        t = Tmux(f"view {p.path}")
        try:
            t.wait_for("live, following")
            p.send_paced(change)
            screen = t.wait_for("acknowledged a baud rate of 1000000")
            assert "write_data" in screen
            t.quit()
        finally:
            t.close()


@tmux
def test_view_of_a_port_that_goes_away_says_so_keeps_the_frames_and_exits_1():
    from dissectors import build

    from livebus import Pty

    p = Pty()
    t = Tmux(f"view {p.path}")
    try:
        t.wait_for("live, following")
        p.send_paced(build("command", "ping", servo_id=1) + build("response", "ping", servo_id=1))
        t.wait_for("[answers 1")
        p.hang_up()
        screen = t.wait_for("live capture ended")
        assert "error: " in screen and "2 records" in screen
        screen = t.quit(1)
        assert "everything before it was shown" in screen.replace("\n", "")  # the error line may wrap
    finally:
        p.close()
        t.close()


@tmux
def test_view_reads_a_capture_on_standard_input_and_keys_from_the_terminal():
    t = Tmux("view - < captures/polling.pcapng")
    try:
        t.wait_for("60 records")
        t.keys("G")
        screen = t.wait_for("Frame 60:")
        assert "     60 " in screen
        t.quit()
    finally:
        t.close()


@tmux
def test_view_follow_shows_what_is_appended_and_quits_at_once(tmp_path):
    from analyzer.model import Chunk
    from analyzer.sources.pcapng import PcapngWriter
    from dissectors import build

    path = tmp_path / "growing.pcapng"
    f = open(path, "wb")
    w = PcapngWriter(f, ["ttyUSB0"])
    t0 = 1_765_000_000_000_000_000
    w.write(Chunk(t0, build("command", "ping", servo_id=1)))
    f.flush()
    t = Tmux(f"view --follow {path}")
    try:
        t.wait_for("1 record")
        w.write(Chunk(t0 + 1_000_000, build("response", "ping", servo_id=1)))
        f.flush()
        t.wait_for("[answers 1")  # appended after the view opened it
        start = time.monotonic()
        t.quit(0)
        assert time.monotonic() - start < 5  # the wait for more ends with q
    finally:
        t.close()
        f.close()


@tmux
def test_n_in_an_empty_view_says_there_is_no_finding_and_q_exits_0(tmp_path):
    from analyzer.sources.pcapng import PcapngWriter

    path = tmp_path / "empty.pcapng"
    with open(path, "wb") as f:
        PcapngWriter(f, ["ttyUSB0"])
    t = Tmux(f"view {path}")
    try:
        t.wait_for("0 records")
        t.keys("n")
        t.wait_for("no further finding")
        screen = t.quit()
        assert "Traceback" not in screen and "error" not in screen
    finally:
        t.close()


@tmux
def test_view_Y_opens_with_the_filter_applied():
    t = Tmux("view -Y 'findings contains resp.missing' captures/misbehaving.pcapng")
    try:
        t.wait_for("1 of 62 match")
        t.quit()
    finally:
        t.close()


@tmux
def test_demo_passes_the_options_after_the_double_dash_to_the_view():
    t = Tmux("demo --seed 1 --fault drop=0.05 -- -Y 'finding'")  # the example of demo --help
    try:
        screen = t.wait_for(" match")
        assert "finding" in screen.splitlines()[0]  # the filter bar, at the top
        t.quit()
    finally:
        t.close()
