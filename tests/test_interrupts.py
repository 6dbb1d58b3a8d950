"""Ctrl-C through a relay thread (pbdr/interrupts.py): OSQP's C library never sees it."""

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# A process that blocks SIGINT before numpy starts its threads, as `pbdr follower` does, then
# solves long QPs with the `osqp` package directly (nothing hands its SIGINTs on) and counts
# the SIGINTs its Python handler sees, and the solves OSQP reports interrupted.
CHILD = r"""
import signal, sys, time
from pbdr.interrupts import relayed_interrupts
with relayed_interrupts():
    import numpy as np, osqp, scipy.sparse as sp
    rng = np.random.default_rng(0)
    n = 200
    M = rng.normal(size=(n, n))
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(M @ M.T + np.eye(n)), rng.normal(size=n), sp.csc_matrix(rng.normal(size=(n, n))),
                 -np.ones(n), np.ones(n), verbose=False)
    seen, statuses = [], []
    signal.signal(signal.SIGINT, lambda *args: seen.append(1))
    print("ready", flush=True)
    deadline = time.time() + float(sys.argv[1])
    while time.time() < deadline:
        statuses.append(solver.solve(raise_error=False).info.status)
    print(len(seen), sum(s == "interrupted" for s in statuses), len(statuses), flush=True)
"""


def test_sigints_reach_the_python_handler_while_osqp_solves():
    count, gap_s = 20, 0.03
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(count * gap_s + 1.0)], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "ready"
    for _ in range(count):
        time.sleep(gap_s)
        child.send_signal(2)
    out, err = child.communicate(timeout=60)
    assert child.returncode == 0, err
    seen, interrupted, solves = (int(v) for v in out.strip().splitlines()[-1].split())
    assert interrupted == 0 and solves > 10  # OSQP never had one
    assert seen >= 0.8 * count  # (two only merge if the child sleeps through both)
