"""The offboard service: fly a MAVLink vehicle with SSNN-APPC (docs/design.md §3, 6, 7, 8). ``python -m offboard [flags]``.

Parts, each with one job:

* :mod:`.options`: what a run is asked to do (``ServiceOptions``, the command line as one value);
* :mod:`.runner`: the lifecycle (``run_service``): signals, the ExitStack of everything opened, exit codes, run folder;
* :mod:`.simproc`: the built-in vehicle (``--sim``), a simbridge child process;
* :mod:`.link`: the MAVLink connection (discovery by answer, signing, commands, parameters, setpoints);
* :mod:`.transport`: the UDP socket: each datagram parsed alone, the pinned vehicle address, counts of the rest;
* :mod:`.tlog`: the capped, rotated tlog;
* :mod:`.decoder`: what the vehicle's HEARTBEAT and state messages say (changes believed when confirmed);
* :mod:`.plausibility`: what a state message may say after the one before it (clock and physics);
* :mod:`.watchdog`: the wall clocks of the link's health; "lost" when the vehicle goes quiet;
* :mod:`.session`: the conversation with the vehicle the other parts share;
* :mod:`.dialects`: PX4 and ArduPilot: mode names, preflight, leaving;
* :mod:`.setpoints`: ``OutputMode`` and the ``WireSetpoint`` encoder;
* :mod:`.flight`: the flight loop;
* :mod:`.schema` and :mod:`.telemetry`: the Zenoh topics and their publisher.
"""

from .options import ServiceOptions
from .runner import run_service
from .setpoints import OUTPUTS, OutputMode

__all__ = ["ServiceOptions", "run_service", "OUTPUTS", "OutputMode"]
