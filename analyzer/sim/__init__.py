"""The virtual bus: simulated servos behind pseudo-terminals (DESIGN "Virtual bus").

    profile.py    motion profiles (basic, time-based, speed-based trapezoids)
    config.py     a servo's configuration table: factory values, write checks
    telemetry.py  voltage, current, power, temperature a servo reports
    servo.py      SimServo: one servo, commands in, response frames out, clock passed in
    faults.py     dropped, corrupted and delayed responses on request
    line.py       the shared wire in time: pacing, turnaround, response order
    ptys.py       raw pseudo-terminals and symlinks to them
    bus.py        Bus: the thread joining the master and sniffer ptys to a Line
    scenarios.py  what the scripted masters send
    master.py     ScriptedMaster: a pyserial client running a scenario
"""
from .bus import Bus
from .faults import Faults, FaultSpec, parse_faults
from .line import Line
from .master import ScriptedMaster
from .servo import SimServo

__all__ = ["Bus", "FaultSpec", "Faults", "Line", "ScriptedMaster", "SimServo", "parse_faults"]
