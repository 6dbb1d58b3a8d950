"""Ctrl-C (SIGINT) and SIGTERM as a request to stop a real-time run at its next safe point.

    with StopRequest() as stop:
        while not stop.requested:
            ...  # one turn of the run; never interrupted half-way

Why not Python's KeyboardInterrupt: it is raised wherever the main thread happens to be,
also half-way through an answer (inside `Simulator.AdvanceTo`, the estimator updated and
the MPC not yet, or inside an LCM handler that C++ called). A flag set by the handler and
read by the loop between samples ends the run at a sample's edge, with the log whole. A
second signal while the first is pending raises KeyboardInterrupt at once (a run stuck in a
turn can still be ended). The handlers are installed also when the process started with
SIGINT ignored (a shell's background job), so the signal a caller sends is always the stop
`pbdr follower` documents. (A SIGINT that lands in an OSQP solve is taken by OSQP's C
library: `systems.qp_backends` hands it on.)

Signal handlers belong to the main thread: in any other thread the request is only
`request()`.
"""

import signal
import threading

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """A context manager: while entered (in the main thread), SIGINT and SIGTERM set
    `requested` instead of raising KeyboardInterrupt; the previous handlers come back on
    exit.

    Attributes:
        requested: True once a stop was asked for.
        signal_name: which signal asked ("SIGINT", "SIGTERM"), None if none or `request()`.
    """

    def __init__(self):
        self.requested = False
        self.signal_name = None
        self._previous = {}

    def request(self) -> None:
        """Asks for the stop (as a signal would)."""
        self.requested = True

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.signal_name = signal.Signals(signum).name

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for number in STOP_SIGNALS:
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def __exit__(self, *exc) -> bool:
        for number, handler in self._previous.items():
            signal.signal(number, handler)
        self._previous.clear()
        return False
