"""The floor under a Python LeafSystem's periodic update: what Drake's dispatch and the port
and state access of `FollowerMpc`'s update cost with no work in between.

    .venv/bin/python benchmarks/bench_leaf_dispatch.py [--calls 5000] [--N 10]

Three LeafSystems with `FollowerBase`'s layout (inputs predicted_target (3N),
current_target, robot_pose, robot_velocity (3 each); discrete groups of 3, STATUS_SIZE and
STATE_SIZE + 3N + 1; a periodic discrete update, the command group as a state output port),
each timed through `EvalUniquePeriodicDiscreteUpdate` (as `pbdr bench` times the MPC
update) on a context with the inputs fixed:
  - "empty": the update returns at once (Drake's dispatch alone);
  - "groups": it takes the three groups' views (`get_mutable_value`), as `FollowerBase._update` does;
  - "groups and reads": also evaluates the two inputs the velocity level reads (robot_pose,
    predicted_target), as `FollowerMpc.compute` does.
Prints p50 / p99 [us] per row, with the machine and its load. A script, never a timed test.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from systems.follower_base import STATE_SIZE, STATUS_SIZE  # noqa: E402


def make_system(N: int, work: str):
    """A LeafSystem with FollowerBase's ports and groups whose update does `work`."""
    from pydrake.systems.framework import EventStatus, LeafSystem

    class Floor(LeafSystem):
        def __init__(self):
            super().__init__()
            self.inputs = [self.DeclareVectorInputPort(name, size) for name, size in
                           (("predicted_target", 3 * N), ("current_target", 3), ("robot_pose", 3),
                            ("robot_velocity", 3))]
            self.groups = [self.DeclareDiscreteState(3), self.DeclareDiscreteState(STATUS_SIZE),
                           self.DeclareDiscreteState(STATE_SIZE + 3 * N + 1)]
            self.DeclarePeriodicDiscreteUpdateEvent(0.01, 0.0, self._update)
            self.DeclareStateOutputPort("command", self.groups[0])

        def _update(self, context, discrete_state):
            if work != "empty":
                for group in self.groups:
                    discrete_state.get_mutable_value(group)
            if work == "groups and reads":
                self.inputs[2].Eval(context)
                self.inputs[0].Eval(context)
            return EventStatus.Succeeded()

    return Floor()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=5000)
    parser.add_argument("--N", type=int, default=10, help="horizon (the predicted target's size is 3N)")
    args = parser.parse_args(argv)
    works = ("empty", "groups", "groups and reads")
    systems = {}
    for work in works:
        system = make_system(args.N, work)
        context = system.CreateDefaultContext()
        for port in system.inputs:
            port.FixValue(context, np.zeros(port.size()))
        systems[work] = (system, context)
    spent = {work: [] for work in works}
    for k in range(args.calls):
        for work in works:  # interleaved: every row saw the same load
            system, context = systems[work]
            context.SetTime(0.01 * k)
            started = time.perf_counter()
            system.EvalUniquePeriodicDiscreteUpdate(context)
            spent[work].append(1e6 * (time.perf_counter() - started))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f} (1 min), python {platform.python_version()}; N = {args.N}")
    print(f"{'update':<20}{'calls':>8}{'p50 [us]':>10}{'p99 [us]':>10}")
    for work in works:
        v = np.array(spent[work][args.calls // 10:])  # the first tenth: warm-up
        print(f"{work:<20}{len(v):>8}{np.percentile(v, 50):>10.1f}{np.percentile(v, 99):>10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
