"""
Subscribed messages a node parses, or logs why it rejected them (no rclpy import).

Every node that follows /joint_states parses it the same way: joints matched by name
(joint_state.joint_state_to_arrays), and a message it cannot use is logged with its typed
reason, at most once a second, and otherwise ignored (the node keeps serving).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from sensor_msgs.msg import JointState

from .cdr_joint_state import decode_joint_state, JointStateReader
from .diagnostics import bad_stamp_status
from .errors import MessageError
from .joint_state import joint_state_to_arrays
from .stamps import time_to_ns

THROTTLE_S = 1.0   # s: at most one log line per rejected input per second


def positions_or_log(msg: JointState, joint_names: Sequence[str], logger,
                     what: str = 'rejected /joint_states', warn: bool = False,
                     check_stamp: bool = False) -> np.ndarray | None:
    """
    Return the positions (n,) of a JointState in `joint_names` order, or None after logging.

    The log line is '<what> (<reason>): <why>' on `logger` (an rclpy logger; error, or
    warning with warn=True), throttled to one a second. Positions in m (insertion) or rad.
    check_stamp: also reject a header.stamp that is not a ROS time (reason 'bad_stamp',
    the check of diagnostics.bad_stamp_status), for outputs stamped like the input.
    """
    log = logger.warning if warn else logger.error
    try:
        q = joint_state_to_arrays(msg, joint_names).position
    except MessageError as e:
        log(f'{what} ({e.reason}): {e}', throttle_duration_sec=THROTTLE_S)
        return None
    if check_stamp and (bad := bad_stamp_status('', msg.header.stamp)) is not None:
        log(f'{what} (bad_stamp): {bad.status[0].message}', throttle_duration_sec=THROTTLE_S)
        return None
    return q


def raw_positions_or_log(reader: JointStateReader, raw: bytes, logger,
                         check_stamp: bool = False) -> tuple[int, np.ndarray] | None:
    """
    Return (stamp ns, positions (n,)) of a serialized /joint_states, or None after logging.

    The usual state is read straight from the bytes (`reader`, built for the node's joint
    names); anything else is decoded and checked in full by positions_or_log, so a state
    is rejected with the same typed reason as a Python message would be ('bad_cdr' for
    bytes that hold no JointState). Positions in m (insertion) or rad.
    """
    got = reader.positions(raw, check_stamp=check_stamp)
    if got is not None:
        return got
    try:
        msg = decode_joint_state(raw)
    except MessageError as e:
        logger.error(f'rejected /joint_states ({e.reason}): {e}', throttle_duration_sec=THROTTLE_S)
        return None
    q = positions_or_log(msg, reader.joint_names, logger, check_stamp=check_stamp)
    return None if q is None else (time_to_ns(msg.header.stamp), q)
