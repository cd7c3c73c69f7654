"""Recorder and replayer benchmark. Prints one table; never asserts.

1. Throughput without loss: a publisher process sends N /joint_states (reliable, keeping
   the stack's depth or 1000 for repair) at a fixed rate; the recorder process (ours: raw
   bytes straight into MCAP) and, as the baseline, a recorder that deserialises every
   message and re-encodes it with mcap_ros2's writer (what a naive rclpy recorder does)
   record it. Lost = sent - in file.
2. Replay timing at 1x: a recording with irregular gaps (5..60 ms) is played by our replayer
   process and by a baseline loop that sleeps for each recorded gap; the error is each
   message's receive time minus its recorded time, less the median of that offset (the
   constant latency does not count).

    ./snake bench recorder [--seconds 2] [--rates 1000 5000 10000 20000]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from snake_msgs_bridge import topics
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.recording import RecordingWriter, read_messages, summarize
from snake_msgs_bridge.testing.isolation import NodeProcess, isolate_environment, lease_domain
from snake_msgs_bridge.testing.machine import describe
from snake_msgs_bridge.testing.probe import Probe

NAMES = ['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4']
GAPS_MS = (5, 20, 60, 7, 33, 12, 45, 5, 25, 50, 9, 30, 15, 40, 6)


# --- helper processes (this file run with --publish / --naive-record / --naive-replay) -------

def publish(rate: float, count: int, depth: int) -> None:
    """Send `count` joint states at `rate` Hz once a subscriber is there; stamp k = sequence.
    The publisher keeps the last `depth` messages for reliable repair."""
    with Probe('bench_publisher') as probe:
        pub = probe.node.create_publisher(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                          topics.reliable(depth))
        assert probe.spin_until(lambda: pub.get_subscription_count() >= 1, 30.0)
        probe.spin_for(0.5)
        msg = arrays_to_joint_state(NAMES, np.zeros(6), np.zeros(6), np.zeros(6))
        start = time.perf_counter()
        k = 0
        while k < count:
            # every millisecond, the messages that are due (sleeping, not spinning, between)
            due = min(count, int((time.perf_counter() - start) * rate) + 1)
            for k in range(k, due):
                msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k
                msg.position[0] = k * 1e-9
                pub.publish(msg)
            k = due
            time.sleep(max(0.0, start + k / rate - time.perf_counter()) if rate < 1000 else 0.001)
        elapsed = time.perf_counter() - start
        probe.spin_for(1.0)
    print(f'{count / elapsed:.0f}')


def naive_record(path: str) -> None:
    """Baseline: deserialised subscription, re-encoded by mcap_ros2's Writer; SIGINT ends it."""
    import rclpy
    from mcap_ros2.writer import Writer
    from rclpy.executors import ExternalShutdownException
    from snake_msgs_bridge.recording import message_definition
    rclpy.init()
    node = rclpy.create_node('naive_recorder')
    with open(path, 'wb') as f:
        writer = Writer(f)
        schema = writer.register_msgdef(topics.JOINT_STATES.type_name, message_definition(topics.JOINT_STATES.type_name))
        qos = topics.reliable(1000)
        node.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                 lambda m: writer.write_message(topics.JOINT_STATES.name, schema, m,
                                                                node.get_clock().now().nanoseconds), qos)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            writer.finish()
            node.destroy_node()
            rclpy.try_shutdown()


def naive_replay(path: str) -> None:
    """Baseline: publish each message after sleeping for its recorded gap."""
    msgs = read_messages(path)
    with Probe('naive_replayer') as probe:
        assert probe.wait_for_subscribers(topics.TIP, timeout=30.0)
        pub = probe.publisher(topics.TIP)
        for prev, m in zip([None] + msgs[:-1], msgs):
            if prev is not None:
                time.sleep((m.log_time_ns - prev.log_time_ns) * 1e-9)
            pub.publish(m.data)
        probe.spin_for(1.0)


# --- measurements -------------------------------------------------------------------------

def run_recorder(kind: str, rate: float, count: int, depth: int, tmp: Path) -> tuple[float, int, int]:
    """(achieved publish rate, messages in the file, lost) for one recorder, rate and depth."""
    path = tmp / f'{kind}-{int(rate)}-{depth}.mcap'
    log = tmp / f'{kind}-{int(rate)}-{depth}.log'
    if kind == 'ours':
        rec = NodeProcess('snake_msgs_bridge', 'recorder', log,
                          params={'output': str(path), 'topics': f"['{topics.JOINT_STATES.name}']"})
        stop = rec.stop
    else:
        out = open(log, 'wb')
        proc = subprocess.Popen([sys.executable, __file__, '--naive-record', str(path)], stdout=out,
                                stderr=subprocess.STDOUT)

        def stop():
            proc.send_signal(2)
            proc.wait(60)
            out.close()
    pub = subprocess.run([sys.executable, __file__, '--publish', str(rate), str(count), str(depth)], capture_output=True,
                         text=True, timeout=600)
    stop()
    achieved = float(pub.stdout.strip().splitlines()[-1]) if pub.returncode == 0 else float('nan')
    stamps = {m.data for m in read_messages(path)}
    got = len(stamps)
    return achieved, got, count - got


def replay_errors(kind: str, path: Path, tmp: Path) -> np.ndarray:
    """Receive-time errors (ms) of one replay of `path` (all on /snake/tip)."""
    recorded = read_messages(path)
    with Probe('bench_replay_probe') as probe:
        box = []
        probe.node.create_subscription(topics.TIP.msg_class, topics.TIP.name,
                                       lambda d, info: box.append(info['received_timestamp']), topics.reliable(1000),
                                       raw=True)
        if kind == 'ours':
            proc = NodeProcess('snake_msgs_bridge', 'replayer', tmp / f'replay-{kind}.log',
                               params={'file': str(path), 'wait_for_subscribers': 30.0})
            alive = proc.alive
        else:
            p = subprocess.Popen([sys.executable, __file__, '--naive-replay', str(path)])
            alive = lambda: p.poll() is None  # noqa: E731
        probe.spin_until(lambda: len(box) == len(recorded), 120.0)
        probe.spin_until(lambda: not alive(), 30.0)
    received = np.array(box, dtype=np.int64)
    logged = np.array([m.log_time_ns for m in recorded], dtype=np.int64)[:len(received)]
    offset = received - logged
    return np.abs(offset - np.median(offset)) / 1e6


def timing_recording(tmp: Path, repeats: int) -> Path:
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    path = tmp / 'timing.mcap'
    writer = RecordingWriter(path)
    writer.add_topic(topics.TIP.name, topics.TIP.type_name, {'history': 'keep_last', 'depth': 10,
                                                             'reliability': 'reliable', 'durability': 'volatile'})
    t = 1_700_000_000_000_000_000
    for k, gap in enumerate([0] + list(GAPS_MS) * repeats):
        t += gap * 1_000_000
        msg = T['geometry_msgs/msg/PointStamped'](
            header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=0, nanosec=k), frame_id='base_link'),
            point=T['geometry_msgs/msg/Point'](x=float(k), y=0.0, z=0.0))
        writer.write(topics.TIP.name, bytes(store.serialize_cdr(msg, 'geometry_msgs/msg/PointStamped')), t)
    writer.finish()
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=2.0, help='publishing time per rate (s)')
    parser.add_argument('--rates', type=float, nargs='+', default=[1000, 5000, 10000, 20000])
    parser.add_argument('--publish', nargs=3, metavar=('RATE', 'COUNT', 'DEPTH'), help=argparse.SUPPRESS)
    parser.add_argument('--naive-record', metavar='PATH', help=argparse.SUPPRESS)
    parser.add_argument('--naive-replay', metavar='PATH', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        return publish(float(args.publish[0]), int(args.publish[1]), int(args.publish[2]))
    if args.naive_record:
        return naive_record(args.naive_record)
    if args.naive_replay:
        return naive_replay(args.naive_replay)

    lease = lease_domain()
    isolate_environment(lease.domain_id)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for depth in (topics.JOINT_STATES.qos.depth, 1000):
            for rate in args.rates:
                count = int(rate * args.seconds)
                ours = run_recorder('ours', rate, count, depth, tmp)
                naive = run_recorder('naive', rate, count, depth, tmp)
                rows.append((depth, rate, count, ours, naive))
        timing = timing_recording(tmp, repeats=10)
        errors = {kind: replay_errors(kind, timing, tmp) for kind in ('ours', 'naive')}
        size = summarize(timing).size_bytes
    print(f'machine: {describe()}')
    print(f'1. /joint_states recording, {args.seconds:g} s per rate; publisher reliable, keeping the last '
          f'{topics.JOINT_STATES.qos.depth} (the stack\'s QoS) or 1000 messages for repair')
    print(f'{"pub depth":>9} {"target msg/s":>12} {"sent":>7} {"achieved":>9} | {"ours: in file":>13} {"lost":>6} | '
          f'{"naive (deserialise + re-encode): in file":>41} {"lost":>6}')
    for depth, rate, count, (a1, g1, l1), (_, g2, l2) in rows:
        print(f'{depth:>9} {rate:>12.0f} {count:>7} {a1:>9.0f} | {g1:>13} {l1:>6} | {g2:>41} {l2:>6}')
    n = len(errors['ours'])
    print(f'2. replay timing at 1x, {n} messages, gaps 5..60 ms ({size} byte file): |receive - recorded| (ms)')
    print(f'{"":>28} {"median":>8} {"p99":>8} {"max":>8}')
    for kind, label in (('ours', 'ours (replayer, steady clock)'), ('naive', 'naive (sleep per gap)')):
        e = errors[kind]
        print(f'{label:>28} {np.median(e):>8.3f} {np.percentile(e, 99):>8.3f} {e.max():>8.3f}')
    lease.release()


if __name__ == '__main__':
    main()
