"""Ctrl-C that no C library can take: SIGINT through a relay thread to Python's handler.

The `osqp` package's C library replaces the process's SIGINT handler while it solves, and a
SIGINT that lands then is its own: it ends the solve, or (after the solve's last check for
it, in the polish) is dropped. `pbdr follower` given one SIGINT at a random moment of a
3 s run went on waiting for samples in 11 of 384 tries (2026-12-17), and never wrote its
log; with the relay in none of 120.
`systems.qp_backends` hands on the SIGINTs OSQP reports; the ones it drops only a process
can keep from it: `relayed_interrupts()` blocks SIGINT in the calling thread, so every
thread started inside inherits the block (numpy's and LCM's among them, when they start
inside) and the kernel can give a SIGINT to none of them; a relay thread takes each with
`sigwait` and hands it to the main thread's Python handler (`_thread.interrupt_main`):
KeyboardInterrupt by default, a `diagrams.stop_request.StopRequest` where one is installed,
nothing where SIGINT was ignored from the start (a shell's background job). Threads started
before (a process that imported numpy first) can still take a SIGINT as before.
"""

import _thread
import contextlib
import signal
import threading


@contextlib.contextmanager
def relayed_interrupts():
    """Runs the block with SIGINT relayed (the module's docstring); where that cannot be
    (not the main thread, no pthread_sigmask) the block runs as it is."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    done = threading.Event()

    def relay():
        while True:
            signal.sigwait({signal.SIGINT})
            if done.is_set():
                return
            _thread.interrupt_main(signal.SIGINT)

    thread = threading.Thread(target=relay, name="pbdr-sigint-relay", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        signal.pthread_kill(thread.ident, signal.SIGINT)  # wakes its sigwait
        thread.join()
        signal.pthread_sigmask(signal.SIG_SETMASK, before)
