"""The companion's flight process: clock, flight sequence, control loop, failsafes, logs.

- :mod:`.clock`: tick sources (wall time, or the autopilot's time from telemetry).
- :mod:`.sequence`: the flight sequence as a per-tick state machine with step timeouts.
- :mod:`.loop`: the control loop (state -> reference -> position law -> guard -> send).
- :mod:`.failsafe`: stale telemetry, takeover by a pilot/autopilot, signals.
- :mod:`.guard`: setpoint validation before sending.
- :mod:`.logs`: run folder, tlog path, loop.csv, summary.json, progress lines.
- :mod:`.process`: wiring from a loaded config to an exit status.
"""
