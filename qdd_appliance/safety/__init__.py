"""Safety: the appliance's state machine, its interlocks and their limits.

- :mod:`.faults`: what can go wrong (a flag per interlock) and what a trip asks for;
- :mod:`.states`: the states, their MAVLink MAV_STATE, and the event record;
- :mod:`.limits`: every threshold, its safe default and the ceiling no config can pass;
- :mod:`.interlocks`: the checks run every tick, each with its policy;
- :mod:`.machine`: the state machine that the interlocks and the operator drive;
- :mod:`.selftest`: BOOT's checks of bus, motor, profile and temperature.

Everything here takes plain values and the time; nothing here touches the bus.
"""
