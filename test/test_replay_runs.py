"""Replay tests: the recorded runs of test/data/ (made by test/data/make_recordings.py) are
fed into fresh nodes; every answer must equal the recorded one exactly (timings excepted).

IK queries on the paper circle and bad inputs (ik_node); torque queries (torque_node); an
obstacle scene with updates and plan requests (obstacle_node + planner_node). The plan scene
also runs from a .db3 conversion of its recording made by rosbags, on wall time and with the
nodes on use_sim_time and /clock from the recording."""
import importlib
import inspect
from pathlib import Path

import pytest
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.testing.replay import QueryReplay, diff_messages
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from snake_msgs_bridge import topics

DATA = Path(__file__).resolve().parent / 'data'
INDEX = yaml.safe_load((DATA / 'recordings.yaml').read_text())
BY_NAME = {t.resolved(): t for t in topics.ALL_TOPICS}   # the index names recorded (absolute) topics


def node_class(package: str, executable: str):
    """The Node subclass an executable's module defines (module <package>.<executable>)."""
    module = importlib.import_module(f'{package}.{executable}')
    found = [c for _, c in inspect.getmembers(module, inspect.isclass)
             if issubclass(c, Node) and c is not Node and c.__module__ == module.__name__]
    assert len(found) == 1, found
    return found[0]


def replay_problems(run: str, path: Path, sim_time: bool = False) -> list[str]:
    """Replay the recording at `path` of the committed run `run` into fresh nodes (with
    use_sim_time and /clock from the recording when `sim_time`); what differs."""
    spec = INDEX[run]
    with Probe(f'replay_{run}') as probe:
        nodes = []
        for n in spec['nodes']:
            params = [Parameter(k, value=v) for k, v in n['params'].items()]
            params += [Parameter('use_sim_time', value=True)] if sim_time else []
            nodes.append(node_class(n['package'], n['executable'])(context=probe.context, parameter_overrides=params))
            probe.add_node(nodes[-1])
        replay = QueryReplay(probe, path,
                             [(BY_NAME[q], [BY_NAME[a] for a in answers]) for q, answers in spec['queries'].items()],
                             state=[BY_NAME[s] for s in spec['state']], clock=sim_time)
        assert replay.wait_for_nodes()
        exchanges = replay.run(timeout=30.0)
        for node in nodes:
            node.destroy_node()
    assert len(exchanges) == sum(1 for m in replay.inputs if m.topic in spec['queries'])
    problems = []
    answered = 0
    for ex in exchanges:
        for topic, recorded in ex.recorded.items():
            replayed = ex.replayed[topic]
            if len(replayed) != len(recorded):
                problems.append(f'{topic} @{ex.stamp_ns}: {len(replayed)} answers, recorded {len(recorded)}')
                continue
            answered += len(recorded)
            for a, b in zip(recorded, replayed):
                problems += [f'{topic} @{ex.stamp_ns}{d}' for d in diff_messages(
                    a, b, atol=0.0, ignore_fields=spec['ignore_fields'], ignore_keys=spec['ignore_keys'])]
    assert answered >= len(exchanges)       # every query had at least its status to compare
    return problems


@pytest.mark.parametrize('run', sorted(INDEX))
def test_replayed_run_reproduces_the_recorded_answers(run):
    problems = replay_problems(run, DATA / INDEX[run]['file'])
    assert not problems, ('\n'.join(problems[:40]) + f'\nIf this change of behaviour is on purpose, regenerate with '
                          f'`./snake exec python test/data/make_recordings.py {run}` and review the diff.')


def to_db3(mcap: Path, out: Path) -> Path:
    """A rosbag2 sqlite3 bag of a recording, converted by rosbags (its reader and writer)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(mcap) as reader, \
            Writer(out, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        for c, t, data in reader.messages():
            writer.write(conns[c.id], t, data)
    return out


@pytest.mark.parametrize('sim_time', [False, True], ids=['wall_time', 'sim_time'])
def test_a_replay_test_runs_from_a_db3_conversion(tmp_path, sim_time):
    """The plan_scene replay test (two nodes, state input, two query topics) from a .db3
    conversion of its recording; with sim_time the nodes run on /clock from the recording."""
    run = 'plan_scene'
    bag = to_db3(DATA / INDEX[run]['file'], tmp_path / 'converted')
    assert [p.suffix for p in bag.iterdir() if p.name != 'metadata.yaml'] == ['.db3']
    problems = replay_problems(run, bag, sim_time=sim_time)
    assert not problems, '\n'.join(problems[:40])


def test_a_changed_node_is_caught():
    """The comparison is not vacuous: a torque_node with a tip wrench answers differently."""
    spec = INDEX['torque_queries']
    with Probe('replay_changed') as probe:
        cls = node_class('snake_dynamics', 'torque_node')
        node = cls(context=probe.context, parameter_overrides=[
            Parameter('tip_wrench', value=[0.0, 0.0, 0.01, 0.0, 0.0, 0.0])])
        probe.add_node(node)
        replay = QueryReplay(probe, DATA / spec['file'], [(topics.DYNAMICS_REQUEST,
                                                          [topics.DYNAMICS_TORQUES, topics.DYNAMICS_STATUS])])
        assert replay.wait_for_nodes()
        exchanges = replay.run(timeout=30.0)
        node.destroy_node()
    torques = [(a, b) for ex in exchanges for a, b in zip(ex.recorded['/snake/dynamics/torques'],
                                                         ex.replayed['/snake/dynamics/torques'])]
    assert len(torques) == 4
    assert all(any('.effort' in d for d in diff_messages(a, b, atol=1e-12)) for a, b in torques)
