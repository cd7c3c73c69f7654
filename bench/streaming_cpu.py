"""
Streaming benchmark, CPU section alone: `./snake bench streaming --only cpu`.

Its own section of docs/benchmarks.md (streaming_cpu), so that measuring the idle and
streaming CPU of the seven nodes (a minute or two) leaves the full streaming section as
its last full run wrote it. Today's (commit BASELINE_REV of bench/streaming.py) beside
ours in one run, interleaved; prints, never asserts.

    ./snake bench streaming_cpu [--window 10] [--main CHECKOUT]
"""

import sys

from bench.streaming import main as streaming_main


def main() -> None:
    sys.argv[1:1] = ['--only', 'cpu']
    streaming_main()


if __name__ == '__main__':
    main()
