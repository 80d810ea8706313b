"""One run session for every world (the twin, the emulated bench, real hardware): rebias → arm → run → stop.

* :mod:`.session`: :class:`Session` (the start-up rebias, arming, each cycle's loop step and the operator's
  business, the stop) and :func:`build_controller` (the one place the controller is built);
* :mod:`.rebias`: the in-run rebias and re-arm rules as a pure state machine (:class:`InRunRebias`);
* :mod:`.messages`: the operator's fault messages; :mod:`.status`: the status line;
* :mod:`.summary`: ``summary.json`` (one writer for every world) and the plots;
* :mod:`.twin`: the twin as a session's world, and one scenario run on it (:func:`run_twin`);
* :mod:`.wallclock`: the wall-clock runner of a session on devices (threads, deadlines, timing).
"""

from powersteer.session.session import Requests, Session, build_controller
from powersteer.session.summary import json_default

__all__ = ["Session", "Requests", "build_controller", "json_default"]
