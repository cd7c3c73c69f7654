"""
planner_node's state machines without ROS (snake_planner.planner_state).

JointStateWatch: fresh -> stale once per silence, refusals while stale, the rest pose
forgotten on a silence or another commander, where a motion from idle starts. OwnCommands:
our stamps told from others', the oldest forgotten. JobSlot: a newer job supersedes the
waiting one, a running one is marked (not returned), cancel marks both.
"""

import threading

import numpy as np
import pytest
from snake_planner.planner_state import (Job, JobSlot, JointStateWatch, MotionOutcome,
                                         OwnCommands, PREEMPTED)

MS = 1_000_000   # ns


def test_a_silence_longer_than_the_timeout_stops_the_motion_once():
    watch = JointStateWatch(0.5)
    assert not watch.took(np.zeros(6))
    assert watch.at_setpoint(None) is None             # nothing received yet: no silence known
    assert watch.at_setpoint(500 * MS) is None          # the timeout itself is not stale
    values = watch.at_setpoint(501 * MS)
    assert values == {'joint_state_age_s': 0.501, 'joint_state_timeout_s': 0.5}
    assert watch.stale
    assert watch.at_setpoint(900 * MS) is None          # once per silence
    assert watch.took(np.ones(6))                       # the states are back
    assert not watch.stale
    assert watch.at_setpoint(600 * MS) is not None      # a new silence stops again


def test_requests_are_refused_while_stale_or_when_the_newest_state_is_old():
    watch = JointStateWatch(0.2)
    assert watch.refusal(None) is None                  # (no state at all: the planner says so)
    assert watch.refusal(0.1) is None
    assert watch.refusal(0.25) == {'joint_state_age_s': 0.25, 'joint_state_timeout_s': 0.2}
    watch.took(np.zeros(6))
    watch.at_setpoint(300 * MS)
    assert watch.refusal(0.0) is not None               # stale until a valid state is taken
    watch.took(np.zeros(6))
    assert watch.refusal(0.0) is None


def test_the_timeout_is_live():
    watch = JointStateWatch(0.5)
    watch.took(np.zeros(6))
    assert watch.at_setpoint(300 * MS) is None
    watch.timeout_s = 0.25
    assert watch.at_setpoint(300 * MS)['joint_state_timeout_s'] == 0.25


def test_a_motion_from_idle_starts_at_our_rest_pose_only_while_the_robot_is_near_it():
    watch = JointStateWatch(0.5)
    assert watch.start(0.5) is None                     # no state yet
    q = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    watch.took(q)
    start, why = watch.start(0.5)
    assert why == 'joint_states' and np.array_equal(start, q)
    rest = q + 0.3
    watch.rested(rest)
    start, why = watch.start(0.5)
    assert why == 'last_setpoint' and np.array_equal(start, rest)
    start, why = watch.start(0.29)                      # the robot is further off than allowed
    assert why == 'joint_states'
    watch.moving()
    assert watch.start(0.5)[1] == 'joint_states'


def test_the_robot_counts_as_at_rest_by_its_velocities_else_by_its_positions():
    watch = JointStateWatch(0.5)
    q = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert not watch.settled(0.01)                      # nothing known yet
    watch.took(q, np.array([0.0, 0.0, -0.02, 0.0, 0.0, 0.0]), 10 * MS)
    assert not watch.settled(0.01) and watch.settled(0.02)
    watch.took(q, np.zeros(6), 20 * MS)
    assert watch.settled(0.01)
    # no velocities: the change of position over the reception times (0.001 rad in 10 ms)
    watch.took(q + [0.0, 0.001, 0.0, 0.0, 0.0, 0.0], None, 30 * MS)
    assert watch.speed == pytest.approx(0.1) and not watch.settled(0.01)
    watch.took(q + [0.0, 0.001, 0.0, 0.0, 0.0, 0.0], None, 40 * MS)
    assert watch.speed == 0.0 and watch.settled(0.01)
    watch.took(q, None, 40 * MS)                        # received at once: speed unknown
    assert watch.speed is None and not watch.settled(0.01)
    watch.took(q, np.array([np.nan] * 6), 50 * MS)      # unusable velocities: by positions
    assert watch.speed == 0.0


def test_resting_ends_on_a_silence_or_another_commander():
    watch = JointStateWatch(0.5)
    watch.took(np.zeros(6))
    assert watch.while_resting(100 * MS, False) == (False, None)   # nothing held
    watch.rested(np.zeros(6))
    assert watch.while_resting(100 * MS, False) == (True, None)
    assert watch.while_resting(100 * MS, True) == (False, None)
    assert watch.rest is None and not watch.stale
    watch.rested(np.zeros(6))
    keep, values = watch.while_resting(700 * MS, False)
    assert not keep and values['joint_state_age_s'] == pytest.approx(0.7)
    assert watch.stale and watch.rest is None and watch.start(0.5)[1] == 'joint_states'


def test_a_silence_while_streaming_forgets_the_rest_pose():
    watch = JointStateWatch(0.5)
    watch.took(np.zeros(6))
    watch.rested(np.ones(6) * 0.1)
    watch.at_setpoint(600 * MS)
    assert watch.rest is None


def test_own_commands_are_told_from_others_and_the_oldest_are_forgotten():
    own = OwnCommands(maxlen=3)
    for k in range(5):
        own.add((1, k))
    assert (1, 4) in own and (1, 2) in own and (1, 1) not in own and (1, 0) not in own
    assert not own.foreign([(1, 3), (1, 4)])
    assert own.foreign([(1, 3), (2, 0)])
    assert not own.foreign([])


def job(seq):
    return Job(np.zeros((1, 3)), 100 + seq, seq, {}, 'ok', 0)


def test_a_newer_job_supersedes_the_waiting_one_and_marks_the_running_one():
    slot = JobSlot()
    active = []
    slot.on_active = active.append
    a, b, c = job(1), job(2), job(3)
    assert slot.submit(a) is None
    assert slot.take() is a and slot.active()
    assert slot.submit(b) is None                       # the running one is marked, not returned
    assert a.cancelled[0] == 'superseded' and a.cancelled[2] == {'superseded_by': 102}
    assert slot.submit(c) is b and b.cancelled is None  # the waiting one is returned to answer
    slot.done(a)
    assert slot.active()
    assert slot.take() is c
    slot.done(c)
    assert not slot.active() and active[-1] is False and True in active


def test_a_superseded_job_is_answered_before_the_newer_one_can_be_taken():
    slot = JobSlot()
    a, b, c = job(1), job(2), job(3)
    slot.submit(a)
    slot.take()
    slot.submit(b)
    taken, during = [], []

    def answer(old):
        # a worker that finished `a` asks for the next job while the answer goes out
        worker = threading.Thread(target=lambda: taken.append(slot.take()))
        worker.start()
        worker.join(0.3)
        during.append((old, list(taken)))
        answer.worker = worker

    assert slot.submit(c, answer) is b
    answer.worker.join(2.0)
    assert during == [(b, [])]          # nothing could be taken before b's answer
    assert taken == [c]                 # then the newer job


def test_a_newer_job_is_queued_even_if_answering_the_superseded_one_fails():
    slot = JobSlot()
    active = []
    slot.on_active = active.append
    a, b = job(1), job(2)
    slot.submit(a)

    def broken(old):
        raise RuntimeError('publisher gone')

    with pytest.raises(RuntimeError):
        slot.submit(b, broken)
    assert slot.active() and active[-1] is True
    assert slot.take() is b


def test_cancel_marks_the_running_and_the_waiting_job():
    slot = JobSlot()
    a, b = job(1), job(2)
    slot.submit(a)
    slot.take()
    slot.submit(job(3))
    a.cancelled = None
    slot.submit(b)
    marked = slot.cancel('cancelled', 'cancelled by the empty request 7', {'cancelled_by': 7})
    assert marked == [a, b] and all(j.cancelled[0] == 'cancelled' for j in marked)
    assert slot.cancel('cancelled', 'again', {}) == []  # each job is marked once


def test_take_waits_for_a_job_and_returns_none_once_closed():
    slot = JobSlot()
    got = []
    worker = threading.Thread(target=lambda: got.append(slot.take()))
    worker.start()
    slot.submit(job(1))
    worker.join(2.0)
    assert got and got[0].seq == 1
    worker = threading.Thread(target=lambda: got.append(slot.take()))
    worker.start()
    slot.close()
    worker.join(2.0)
    assert not worker.is_alive() and got[-1] is None


def test_a_job_is_answered_once():
    j = job(1)
    assert j.answer()
    j.cancelled = ('superseded', 'superseded by the request 9', {'superseded_by': 9})
    assert not j.answer() and not j.answer()


def test_motion_outcome_is_said_once_and_only_after_the_answer():
    said = []

    def say(what):
        return lambda: said.append(what)

    # ended after the answer: due at once, and no other ending after it
    after = MotionOutcome()
    assert after.answered() is None
    assert after.end(PREEMPTED, say('preempted')) is True
    assert after.end('cancelled', say('cancelled')) is False and after.ended == PREEMPTED
    # ended before the answer: not due yet; the answer hands its say() over, once
    before = MotionOutcome()
    assert before.end('cancelled', say('cancelled early')) is False
    assert before.end(PREEMPTED, say('preempted late')) is False
    before.answered()()
    assert before.answered() is None and before.ended == 'cancelled'
    assert said == ['cancelled early']
    # never answered: never told
    never = MotionOutcome()
    assert never.end('stale_joint_states', say('stale')) is False and said == ['cancelled early']


def test_motion_outcome_ends_once_from_many_threads():
    outcome = MotionOutcome()
    outcome.answered()
    due = []
    threads = [threading.Thread(target=lambda k=k: due.append(outcome.end(PREEMPTED, print)))
               for k in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert due.count(True) == 1 and len(due) == 16
