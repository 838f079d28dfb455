"""Onboard autopilot: pure code that would run unchanged on a vehicle.

No sockets, files, clocks or printing here: functions take measurements and time steps
and return commands. See ``autopilot.types`` for the contract every controller follows.
"""
