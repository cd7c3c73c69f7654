"""
Sum the per-test CPU and wall seconds that conftest.py writes with SNAKE_TEST_CPU=FILE.

    SNAKE_TEST_CPU=/tmp/cpu ./snake test ...
    python -m testkit.cpu_report /tmp/cpu [--tests N]

Prints the files by CPU seconds (user + sys of the pytest process and the node processes it
reaped), with their wall seconds and test count, then the N costliest tests.
"""
import argparse
from collections import defaultdict
import glob


def read(prefix: str):
    """Return [(node id, cpu s, wall s)] from every FILE.<pid> of a run."""
    rows = []
    for path in sorted(glob.glob(f'{glob.escape(prefix)}.[0-9]*')):
        if not path.rsplit('.', 1)[1].isdigit():
            continue                      # FILE.out, FILE.log, ...: not a pytest process's
        with open(path) as f:
            for line in f:
                nodeid, cpu, wall = line.rstrip('\n').split('\t')
                rows.append((nodeid, float(cpu), float(wall)))
    return rows


def main(argv=None) -> int:
    """Print the per-file table and the costliest tests."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('prefix', help='the SNAKE_TEST_CPU value of the run')
    parser.add_argument('--tests', type=int, default=25, help='how many single tests to list')
    args = parser.parse_args(argv)
    rows = read(args.prefix)
    files = defaultdict(lambda: [0.0, 0.0, 0])
    for nodeid, cpu, wall in rows:
        f = files[nodeid.split('::', 1)[0]]
        f[0] += cpu
        f[1] += wall
        f[2] += 1
    print(f'{"file":<60} {"cpu s":>8} {"wall s":>8} {"tests":>6}')
    for name, (cpu, wall, n) in sorted(files.items(), key=lambda kv: -kv[1][0]):
        print(f'{name:<60} {cpu:8.1f} {wall:8.1f} {n:6d}')
    print(f'{"total":<60} {sum(r[1] for r in rows):8.1f} {sum(r[2] for r in rows):8.1f} '
          f'{len(rows):6d}')
    print()
    for nodeid, cpu, wall in sorted(rows, key=lambda r: -r[1])[:args.tests]:
        print(f'{cpu:8.1f} {wall:8.1f}  {nodeid}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
