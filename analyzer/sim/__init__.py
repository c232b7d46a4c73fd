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

Import the module that is needed (analyzer.sim.bus, ...): the package imports none, so
that the scenarios' names, here for `sim --help`, come without the dissectors.
"""

# The scripted masters' scenarios (scenarios.py), with what each sends.
SCENARIOS = {
    "polling": "data monitor and read position, round-robin over the servos",
    "motion": "moves of every kind, sync and async moves, stops, a sync data monitor, in a loop",
    "motion+polling": "motion, with polling while the servos move",
}
