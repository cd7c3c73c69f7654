"""
Run the property and stress tests at their full counts (the suite runs lighter ones).

`./snake test` keeps under five minutes by running these tests with smaller counts; this
benchmark runs the same tests, unchanged, with `--full-counts` (SNAKE_FULL_COUNTS=1, read by
the test modules), one pytest process each, and prints a table: test, count in the suite,
full count, outcome, wall time. The load average is printed before and after (the machine
may be shared). Exit status: 0 when every test passed.

    ./snake bench full_counts [-k EXPR] [--list]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import platform
import re
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parent.parent

#: (pytest node id, what is counted, count in ./snake test, full count)
TESTS = (
    ('test/test_teleop_property.py::'
     'test_every_setpoint_keeps_cap_line_limits_and_clearance_from_random_starts',
     'random start poses', 125, 1000),
    ('test/test_reliability_fuzz_motion.py', 'fuzzed msgs (obstacle, planner in, teleop)',
     500, 2000),
    ('snake_msgs_bridge/test/test_spin.py::test_signals_at_random_moments_never_cut_a_callback',
     'child runs signalled per case', 3, 5),
    ('test/test_reliability_fuzz_queries.py', 'fuzzed messages per subscription', 500, 2000),
    ('test/test_reliability_fuzz_bridge.py::test_description_node_survives_fuzzed_joint_states',
     'fuzzed /joint_states', 500, 2000),
    ('test/test_system_recorder_stress.py', 'recorder runs stopped by a signal', 8, 50),
    ('test/test_reliability_safety.py::test_planned_samples_keep_limits_and_clearance_over_'
     'random_scenes', 'random scenes', 100, 200),
    ('snake_kinematics/test/test_geometric_ik.py::'
     'test_family_intervals_match_a_dense_scan_of_h', 'FK-sampled targets', 20, 60),
    ('snake_kinematics/test/test_geometric_ik.py::'
     'test_dls_refinement_where_the_family_has_no_in_limit_member', 'targets', 3, 20),
)


def load() -> str:
    """Return the 1, 5 and 15 minute load averages."""
    return ' '.join(f'{v:.2f}' for v in os.getloadavg())


def run(nodeid: str) -> tuple[str, float, str]:
    """Run one node id at full counts; (outcome line, wall s, output tail)."""
    env = dict(os.environ, SNAKE_FULL_COUNTS='1')
    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '--full-counts',
         nodeid],
        cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    lines = [ln for ln in done.stdout.splitlines() if ln.strip()]
    summary = next((ln for ln in reversed(lines) if re.search(r'passed|failed|error', ln)),
                   f'exit {done.returncode}')
    summary = re.sub(r'=+', '', summary).strip()
    return summary, wall, '' if done.returncode == 0 else done.stdout[-3000:] + done.stderr[-2000:]


def main(argv=None) -> int:
    """Run the tests of TESTS (or those whose id matches -k) at full counts."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('-k', default='', help='only node ids containing this text')
    parser.add_argument('--list', action='store_true', help='print the table of counts only')
    args = parser.parse_args(argv)
    chosen = [t for t in TESTS if args.k in t[0]]
    print(f'machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, '
          f'Python {platform.python_version()}; load average {load()}')
    print(f'{"test":<72} {"counted":<34} {"suite":>6} {"full":>6} {"wall s":>7}  outcome')
    failed = 0
    for nodeid, what, quick, full in chosen:
        if args.list:
            outcome, wall = '-', float('nan')
        else:
            outcome, wall, tail = run(nodeid)
            if tail:
                failed += 1
                print(tail, file=sys.stderr)
        print(f'{nodeid.split("::")[-1][:72]:<72} {what:<34} {quick:>6} {full:>6} {wall:>7.1f}'
              f'  {outcome}', flush=True)
    print(f'load average after: {load()}')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
