"""Real-time deployment: a fixed-rate control loop over a real link.

- :func:`run`: a controller at a fixed rate on the monotonic clock, with deadline monitoring,
  a watchdog (safe stop) and a clean stop on Ctrl-C; returns a :class:`RealtimeResult`, a
  :class:`~omnictrl.ClosedLoopResult` with the loop's timing.
- :class:`IO`: what the loop reads measurements from and writes commands to;
  :class:`UDPIO` (UDP, the packets of :mod:`omnictrl.realtime.packet`) and :class:`LocalIO`
  (a plant in this process).
- :class:`PlantServer`: a plant stepping in real time behind a UDP socket
  (``omnictrl serve-plant``).
"""

from __future__ import annotations

from .io import IO, UDPIO, LocalIO, PlantInfo, PlantMeasurement, check_host, format_url, parse_url
from .loop import check_plant, plot_run, plot_timing, run
from .packet import DROP_REASONS, PacketError, Receiver
from .result import RealtimeResult, RealtimeStats
from .server import PlantServer, ServerStats

__all__ = [
    "DROP_REASONS",
    "IO",
    "LocalIO",
    "PacketError",
    "PlantInfo",
    "PlantMeasurement",
    "PlantServer",
    "RealtimeResult",
    "RealtimeStats",
    "Receiver",
    "ServerStats",
    "UDPIO",
    "check_host",
    "check_plant",
    "format_url",
    "parse_url",
    "plot_run",
    "plot_timing",
    "run",
]
