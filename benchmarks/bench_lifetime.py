"""Benchmark: no process outlives the launcher of a distributed run (10 trials per signal by default).

Run: ``python benchmarks/bench_lifetime.py [--trials 10] [--seed 20261215]``.  Each trial starts
``cenav run paper --mode distributed`` on a 5000-cycle mission, sends SIGKILL, SIGTERM or SIGHUP to the
launcher at a seeded random moment (after 1-600 of the agents' replies), and counts the run's processes
still alive 5 s later.  Prints one line per trial and the totals; exit status 1 if any process was left.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_lifetime import GONE_WITHIN_S, launcher_death, random_replies


def main() -> int:
    """Run the trials; print them and the totals."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10, help="trials per signal (default 10)")
    parser.add_argument("--seed", type=int, default=20261215, help="seed of the random moments")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    left_total, worst_s = 0, 0.0
    with tempfile.TemporaryDirectory(prefix="bench-lifetime-") as tmp:
        for sig in (signal.SIGKILL, signal.SIGTERM, signal.SIGHUP):
            left, times = 0, []
            for i in range(args.trials):
                trial = launcher_death(Path(tmp) / f"{sig.name}-{i}", sig, random_replies(rng))
                left += trial.left
                times.append(trial.gone_s)
                print(
                    f"{sig.name} #{i}: after {trial.replies} replies, launcher status {trial.launcher_status}, "
                    f"all gone in {trial.gone_s:.2f} s, left {trial.left}",
                    flush=True,
                )
            print(f"{sig.name}: {args.trials} trials, {left} process(es) left after {GONE_WITHIN_S:g} s, "
                  f"slowest {max(times):.2f} s")  # fmt: skip
            left_total += left
            worst_s = max(worst_s, *times)
    print(f"total: {3 * args.trials} trials, {left_total} process(es) left, slowest {worst_s:.2f} s")
    return 1 if left_total else 0


if __name__ == "__main__":
    sys.exit(main())
