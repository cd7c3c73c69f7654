"""
Stress: the real recorder process, stopped by a signal at a random moment.

8 runs (50 with --full-counts: ./snake bench full_counts), each recording a 5000 msg/s stream
(bursts of 50 messages every 10 ms) and stopped by SIGINT or SIGTERM at a random moment — half
of the signals sent between two publishes of a burst, half between bursts. Chunk sizes vary
(16 KiB .. 1 MiB, by turns: every size with both kinds of stop in any 8 runs) so stops fall
both inside the first chunk and after several.

Each file must be finished and read alike by rosbags and mcap + mcap_ros2 with counts equal
to its summary (recording_readers.check_recording); every message listed must decode to
exactly what was sent (its index k is in the stamp); the recorded indices must be 0, 1, ...
without a gap (reliable transport, the recorder matched before the first message), so
messages lost = missing first ones + gaps, damaged = decoded but different. A few runs go
in parallel (each its own topics and recorder node name) to keep the wall time near a minute.
"""
from concurrent.futures import ThreadPoolExecutor
import dataclasses
import os
import random
import signal
import threading
import time

import numpy as np
import pytest
from recording_readers import check_recording, read_with_rosbags
from sensor_msgs.msg import JointState
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.testing.isolation import NodeProcess
from snake_msgs_bridge.testing.probe import Probe

pytestmark = pytest.mark.system

FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
# 8: every chunk size with both kinds of stop (run i: size (i // 2) % 4, kind i % 2)
RUNS = 50 if FULL_COUNTS else 8
PARALLEL = 3
RATE_HZ = 5000
BURST = 50                          # messages per burst; a burst every BURST / RATE_HZ s
NAMES = ['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4']
BASE = np.arange(6) * 0.01
# Recorder queue (messages): 4 s of the stream, so a recorder the shared machine starves for
# a while still loses nothing; what is measured is what a stop does to the file.
QUEUE_DEPTH = 4 * RATE_HZ


def sent(k: int) -> JointState:
    msg = JointState(name=NAMES, position=BASE + k * 1e-3, velocity=np.full(6, k * 0.5))
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k
    msg.header.frame_id = f'k{k}'
    return msg


def intact(k: int, m) -> bool:
    expected = sent(k)
    return (list(m.name) == NAMES and m.header.frame_id == expected.header.frame_id
            and m.header.stamp.sec == 1
            and np.array_equal(np.asarray(m.position), expected.position)
            and np.array_equal(np.asarray(m.velocity), expected.velocity) and len(m.effort) == 0)


def one_run(i: int, tmp_path, seed: int) -> dict:
    rng = random.Random(seed)
    topic, node = f'/stress_{i}/joint_states', f'stress_recorder_{i}'
    # its own latched status topic: on a shared one (depth 1) another recorder's status can
    # replace this one's before the probe takes it
    status_topic = dataclasses.replace(topics.RECORDER_STATUS, name=f'/stress_{i}/recorder_status')
    path = tmp_path / f'run_{i}.mcap'
    sig = rng.choice([signal.SIGINT, signal.SIGTERM])
    mid_burst = i % 2 == 0
    stop_after = rng.uniform(0.05, 0.6)           # s of streaming before the signal
    chunk = (16 << 10, 64 << 10, 256 << 10, 1 << 20)[(i // 2) % 4]   # i % 2: the stop's kind
    proc = NodeProcess('snake_msgs_bridge', 'recorder', tmp_path / f'run_{i}.log',
                       params={'output': str(path), 'topics': f"['{topic}']", 'chunk_size': chunk,
                               'queue_depth': QUEUE_DEPTH},
                       remaps={'__node': node, topics.RECORDER_STATUS.name: status_topic.name})
    count = 0
    try:
        with Probe(f'stress_probe_{i}') as probe:
            pub = probe.node.create_publisher(JointState, topic, topics.reliable(RATE_HZ))
            statuses = probe.subscribe(status_topic)

            def matched() -> bool:
                mine = [s for s in statuses if s.status[0].name == node]
                return bool(mine) and int(status_values(mine[-1]).get(topic, 0)) >= 1

            assert probe.spin_until(matched, 60.0), (
                proc.output(), proc.alive(), probe.node.get_node_names(),
                [status_values(s) for s in statuses if s.status[0].name == node])
            start = time.monotonic()
            signalled_at = None
            burst_time = start
            while proc.alive() and time.monotonic() - start < stop_after + 10.0:
                cut = rng.randrange(1, BURST) if mid_burst else None
                for j in range(BURST):
                    due = time.monotonic() - start >= stop_after
                    if signalled_at is None and j == cut and due:
                        proc.proc.send_signal(sig)               # between two publishes
                        signalled_at = count
                    pub.publish(sent(count))
                    count += 1
                burst_time += BURST / RATE_HZ
                due = time.monotonic() - start >= stop_after
                if signalled_at is None and not mid_burst and due:
                    proc.proc.send_signal(sig)                   # between bursts
                    signalled_at = count
                time.sleep(max(0.0, burst_time - time.monotonic()))
            assert signalled_at is not None
            code = proc.proc.wait(30.0)
    finally:
        proc.stop()
    assert code == 0, proc.output()
    listed = check_recording(path)
    msgs = read_with_rosbags(path).get(topic, [])
    ks = [m.header.stamp.nanosec for m in msgs]
    damaged = sum(not intact(k, m) for k, m in zip(ks, msgs))
    gaps = sum(b - a - 1 for a, b in zip(ks, ks[1:]) if b > a + 1)
    path.unlink()            # checked here already; the conftest's check would repeat it
    return {'run': i, 'signal': signal.Signals(sig).name, 'mid_burst': mid_burst, 'chunk': chunk,
            'sent_before_signal': signalled_at, 'sent': count, 'listed': listed.get(topic, 0),
            'readable': len(msgs), 'first': ks[0] if ks else None, 'gaps': gaps,
            'damaged': damaged,
            'ordered': ks == sorted(ks), 'elapsed_s': round(time.monotonic() - start, 2)}


def test_recorders_stopped_at_random_moments_leave_complete_files(tmp_path):
    t0 = time.monotonic()
    seed = random.randrange(1 << 30)
    lock = threading.Lock()
    results = []

    def run(i):
        r = one_run(i, tmp_path, seed + i)
        with lock:
            results.append(r)
        return r

    with ThreadPoolExecutor(PARALLEL) as pool:
        list(pool.map(run, range(RUNS)))
    wall = time.monotonic() - t0
    lost = sum((r['first'] or 0) + r['gaps'] for r in results)
    damaged = sum(r['damaged'] for r in results)
    recorded = sum(r['readable'] for r in results)
    print(f'\nrecorder stress (seed {seed}): {len(results)} runs, '
          f'{sum(r["listed"] == r["readable"] for r in results)} files complete and readable, '
          f'{recorded} messages recorded of {sum(r["sent"] for r in results)} sent '
          f'({sum(r["sent_before_signal"] for r in results)} before the signals), lost {lost}, '
          f'damaged {damaged}; {sum(r["mid_burst"] for r in results)} signals mid-burst, '
          f'{sum(r["signal"] == "SIGTERM" for r in results)} SIGTERM; chunk sizes '
          f'{sorted({r["chunk"] for r in results})}; wall {wall:.1f} s')
    assert len(results) == RUNS
    for r in results:
        assert r['listed'] == r['readable'] > 0, r
        assert r['ordered'] and r['first'] == 0 and r['gaps'] == 0 and r['damaged'] == 0, r
