"""
./snake demo end to end with a small --points.

Exit code, run folder contents, and two report figures recomputed from the MCAP recording with
other tools (rosbags + pinocchio).
"""
import os
from pathlib import Path
import re
import signal
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from rosbags.highlevel import AnyReader
from snake_description import default_model
from snake_description.urdf import build_pinocchio_model

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo') / 'run'
    proc = subprocess.run([
        sys.executable, '-m', 'demo', '--points', '4', '6', '--out', str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, proc.stdout


def _row(report: str, label: str) -> str:
    line = next(ln for ln in report.splitlines() if ln.startswith(f'| {label}'))
    return line.split('|')[2].strip()


def _messages(bag: Path) -> dict:
    out = {}
    with AnyReader([bag]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def test_run_folder_holds_recording_report_and_figures(run):
    out, stdout = run
    assert 'done in' in stdout and 'report:' in stdout
    assert (out / 'recording' / 'metadata.yaml').is_file()
    assert (out / 'recording' / 'recording_0.mcap').stat().st_size > 10_000
    for name in ('report.md', 'report.html'):
        assert (out / name).stat().st_size > 1000
    html = (out / 'report.html').read_text()
    pngs = sorted(out.glob('*.png'))
    assert {p.name for p in pngs} == {'poses_n4.png', 'poses_n6.png', 'motion_profiles.png',
                                      'torques_n4.png', 'torques_n6.png', 'clearance.png'}
    from matplotlib.image import imread   # here, not at import: collection imports this
    # module in every pytest-xdist worker, and only one of them runs it
    for png in pngs:
        h, w = imread(png).shape[:2]
        assert w >= 600 and h >= 300, png
    assert html.count('data:image/png;base64,') == len(pngs)   # self-contained


def test_report_numbers_agree_with_the_recording(run):
    out, _ = run
    report = (out / 'report.md').read_text()
    msgs = _messages(out / 'recording')
    model = default_model()
    pmodel = build_pinocchio_model(model)
    data = pmodel.createData()
    base, tip = pmodel.getFrameId('base_link'), pmodel.getFrameId('link_6')
    requests = {(m.header.stamp.sec, m.header.stamp.nanosec): m.point for _,
                m in msgs['/snake/ik/request']}
    errors = []
    for _, sol in msgs['/snake/ik/solution']:
        q = np.array([dict(zip(sol.name, sol.position))[n] for n in model.joint_names])
        pin.framesForwardKinematics(pmodel, data, q)
        p = (data.oMf[base].inverse() * data.oMf[tip]).translation
        target = requests[(sol.header.stamp.sec, sol.header.stamp.nanosec)]
        errors.append(np.linalg.norm(p - [target.x, target.y, target.z]))
    assert len(requests) == 10
    reach = 100.0 * np.sum(np.array(errors) < 1e-3) / len(requests)
    assert float(_row(report, 'reachability within 1 mm (%)')) == pytest.approx(reach, abs=0.05)
    durations = [t.points[-1].time_from_start.sec + t.points[-1].time_from_start.nanosec * 1e-9
                 for _, t in msgs['/snake/plan/trajectory']]
    reported = [float(x)
                for x in re.findall(r'n=\d+: ([0-9.]+)', _row(report, 'motion duration incl.'))]
    assert reported == pytest.approx(durations, abs=1e-3)


def test_recorded_motion_stays_within_position_limits(run):
    out, _ = run
    model = default_model()
    msgs = _messages(out / 'recording')
    for topic in ('/joint_states', '/snake/joint_command'):
        Q = np.array([[dict(zip(m.name, m.position))[n] for n in model.joint_names] for _,
                      m in msgs[topic]])
        assert len(Q) > 50
        assert np.all(Q >= model.lower - 1e-12) and np.all(Q <= model.upper + 1e-12), topic


def _processes_with_domain(domain: str) -> list[int]:
    pids = []
    for env in Path('/proc').glob('[0-9]*/environ'):
        try:
            if f'ROS_DOMAIN_ID={domain}'.encode() in env.read_bytes().split(b'\0'):
                pids.append(int(env.parent.name))
        except OSError:
            continue
    return pids


def _nodes_with_domain(domain: str) -> list[int]:
    """Return the processes on `domain` whose parent is not on it (a node, not its child)."""
    pids = _processes_with_domain(domain)
    nodes = []
    for pid in pids:
        try:
            ppid = int(Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid not in pids:
            nodes.append(pid)
    return nodes


def test_ctrl_c_stops_every_node_and_leaves_a_valid_recording(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'demo', '--points', '30', '--out', str(out)], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ),
        # SIGINT as a shell gives it: an ignored SIGINT is inherited across exec, and in the
        # full suite's processes something had left it ignored (the demo then ran to its end)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    domain, lines, nodes = None, [], None
    for line in proc.stdout:
        lines.append(line)
        m = re.search(r'ROS_DOMAIN_ID=(\d+)', line)
        domain = m.group(1) if m else domain
        if 'nodes: done' in line and domain is not None:
            # the seven nodes (the demo itself set the variable at run time, so /proc does not
            # show it); a node's own children (planner_node forks its plan process) are not
            # counted as nodes. Counted here, so that the signal below follows its line at once
            # (counted after it, on the loaded machine the demo had finished before the signal)
            nodes = _nodes_with_domain(domain)
        if 'plan through' in line:   # the study is running
            break
    proc.send_signal(2)  # SIGINT, as Ctrl-C
    assert nodes is not None and len(nodes) == 7, ''.join(lines)
    rest, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, ''.join(lines) + rest
    assert _processes_with_domain(domain) == [], 'orphaned processes'
    msgs = _messages(out / 'recording')   # finished MCAP with summary, readable by rosbags
    assert len(msgs['/snake/ik/request']) == 30
