"""The viewer's update rate and CPU cost: /joint_states at 100 Hz in, joint states shown
per second (pushed to the page) and the CPU of the viewer process and of the browser.

    ./snake bench viewer [--seconds 20] [--rate 100]

Runs description_node and the viewer as their own processes on a private domain; this
process publishes /joint_states (a slow sine on every joint) at --rate. Two phases of
--seconds each: no page connected (the baseline: the node's cost of following the topic),
then one headless Chromium page (DevTools, software WebGL) connected. CPU is utime+stime
from /proc of the viewer and of every chromium process, per second of wall time.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from snake_description import default_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.testing.isolation import NodeProcess, isolate_environment, lease_domain
from snake_msgs_bridge.testing.probe import Probe
from snake_viewer import browser
from snake_viewer.viewer_node import VIEWER_STATUS

TICK = os.sysconf('SC_CLK_TCK')


def cpu_s(pids) -> float:
    total = 0
    for pid in pids:
        try:
            fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except (OSError, IndexError):
            pass
    return total / TICK


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for child in Path(f'/proc/{p}/task/{p}/children').read_text().split():
                todo.append(int(child))
        except OSError:
            pass
    return out


def phase(probe, model, pids_fn, seconds, rate, statuses):
    pub = probe.publisher(topics.JOINT_STATES)
    n0 = len(statuses)
    c0, t0 = cpu_s(pids_fn()), time.monotonic()
    k, next_t = 0, t0
    while time.monotonic() - t0 < seconds:
        q = 0.3 * np.sin(np.full(model.n_joints, 0.5 * k / rate)) * np.ones(model.n_joints)
        q[0] = 0.001
        pub.publish(arrays_to_joint_state(model.joint_names, q, stamp_ns=time.time_ns()))
        k += 1
        next_t += 1.0 / rate
        probe.spin_until(lambda: time.monotonic() >= next_t, max(0.0,
                                                                 next_t - time.monotonic()) + 0.01)
    wall = time.monotonic() - t0
    cpu = cpu_s(pids_fn()) - c0
    shown = [float(status_values(s).get('shown_rate_hz', 'nan')) for s in statuses[n0:]
             if 'shown_rate_hz' in status_values(s)]
    return k / wall, (np.median(shown[1:]) if len(shown) > 1 else float('nan')), cpu / wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--rate', type=float, default=100.0)
    args = ap.parse_args(argv)
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    model = default_model()
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    logs = Path(tempfile.mkdtemp(prefix='bench-viewer-'))
    desc = NodeProcess('snake_description', 'description_node', logs / 'description.log')
    viewer = NodeProcess('snake_viewer', 'viewer', logs / 'viewer.log', params={'port': port})
    chrome = None
    try:
        with Probe('bench_viewer') as probe:
            statuses = probe.subscribe(VIEWER_STATUS)
            assert probe.wait_for_subscribers(topics.JOINT_STATES, count=2, timeout=30.0)
            assert probe.spin_until(lambda: statuses, 30.0)
            rows = []
            sent, shown, cpu = phase(probe, model, lambda: [viewer.pid], args.seconds, args.rate,
                                     statuses)
            rows.append(('no page (baseline)', sent, shown, cpu, float('nan')))
            profile = tempfile.mkdtemp(prefix='bench-chromium-')
            chrome = subprocess.Popen([browser.chromium(), '--headless=new', '--no-sandbox',
                                       '--use-angle=swiftshader',
                                       '--enable-unsafe-swiftshader', '--window-size=1280,800',
                                       f'--user-data-dir={profile}', f'http://127.0.0.1:{port}/'],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            assert probe.spin_until(lambda: statuses
                                    and int(status_values(statuses[-1])['clients']) >= 1, 60.0)
            probe.spin_for(5.0)     # let the page load its scene
            c0 = cpu_s(descendants(chrome.pid))
            t0 = time.monotonic()
            sent, shown, cpu = phase(probe, model, lambda: [viewer.pid], args.seconds, args.rate,
                                     statuses)
            browser_cpu = (cpu_s(descendants(chrome.pid)) - c0) / (time.monotonic() - t0)
            rows.append(('one page connected', sent, shown, cpu, browser_cpu))
    finally:
        if chrome is not None:
            chrome.terminate()
            chrome.wait(timeout=10)
        viewer.stop()
        desc.stop()
        lease.release()
    print(f'viewer bench: /joint_states at {args.rate:.0f} Hz for {args.seconds:.0f} s per phase, '
          f'{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}')
    print('| phase | sent (Hz) | shown by the viewer (Hz, median) | viewer CPU (cores) | '
          'chromium CPU (cores) |')
    print('|---|---|---|---|---|')
    for name, sent, shown, cpu, bcpu in rows:
        print(f'| {name} | {sent:.1f} | {shown:.1f} | {cpu:.3f} | {bcpu:.3f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
