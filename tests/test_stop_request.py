"""Ctrl-C and SIGTERM as a stop request (diagrams/stop_request.py)."""

import signal

import pytest

from diagrams.stop_request import StopRequest


def test_a_signal_sets_the_request_a_second_one_interrupts_and_the_old_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM)
    with StopRequest() as stop:
        assert not stop.requested
        signal.raise_signal(signal.SIGTERM)
        assert stop.requested and stop.signal_name == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


def test_ctrl_c_stops_a_process_that_started_with_sigint_ignored():
    """A shell's background job starts with SIGINT ignored: the stop it documents still works
    inside, and outside it stays ignored as it was."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with StopRequest() as stop:
            signal.raise_signal(signal.SIGINT)
            assert stop.requested and stop.signal_name == "SIGINT"
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        signal.raise_signal(signal.SIGINT)  # ignored again: nothing happens
    finally:
        signal.signal(signal.SIGINT, previous)
