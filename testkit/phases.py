"""
Which tests the suite's phases run, and in what order (read by conftest.py and `snake`).

SERIAL: the timing-sensitive tests `./snake test` runs after the parallel phase, without the
parallel phase's node tests, each with its reason; SERIAL_HEAVY: those of them that load the
machine (and the one most sensitive to load), which never run beside each other (the serial
phase has two workers). COMPUTE: the files of tests that start no ROS (no rclpy context, no
node process; CPU only), which `./snake test` runs beside both phases at the scheduler's idle
priority, so that they use only the CPU time the other tests leave idle. LONG_FIRST: the files
handed to the workers first. This module has no side effects (no domain lease, no rclpy), so
the `snake` script can ask it for a phase's files (`python -m testkit.phases serial|compute`)
and let pytest collect only those.
"""
from __future__ import annotations

#: Timing-sensitive tests, run after the parallel phase without other node tests (node ids
#: or files), each with the reason (the compute lane may still run beside them, at idle
#: priority). Each failed under load: in a full serial run on a machine loaded to 7..13
#: (the other helpers' builds and tests), or in the parallel phase; everything else passed
#: in both.
SERIAL = {
    # 5000 msg/s streams into real recorder processes, stopped at random moments
    'test/test_system_recorder_stress.py': 'recorder stress',
    # publishing rates and stamp grids of robot_node measured over 10 s
    'test/test_system_dynamics.py::test_robot_node_rates_over_10_s_from_stamps': 'rates',
    # SIGKILL/restart of each node mid-motion, with a bounded allowance for late states
    'test/test_reliability_restarts.py': 'real-time margins after restarts',
    # command continuity of a pre-empting plan (planning in the request callback)
    'test/test_reliability_fuzz_motion.py::'
    'test_planner_commands_stay_continuous_through_bursts_of_requests': 'real-time margins',
    # the in-process planner's stream must publish half the setpoints of its last motion:
    # 40 of 127 in a fresh clone's parallel phase (4:55 that run), 53 of 187 with 4 workers
    'test/test_reliability_fuzz_motion.py::'
    'test_planner_node_answers_2000_fuzzed_plan_requests': 'real-time margins',
    # teleop_node's command grid and command-to-motion wall time against the straight-line
    # bound (failed under 3 workers at load 8..9); the file's +x test, where nothing may move
    # and the cap is checked on stamps, runs in the parallel phase
    'test/test_system_teleop.py::test_circle_centre_reached_from_q0_in_time':
        'latency and real-time margins',
    'test/test_system_teleop.py::test_circle_centre_reached_from_q0_in_the_default_scene':
        'latency and real-time margins',
    # the tip's speed over wall time: robot_node plays the setpoints back by their stamps and
    # falls behind when teleop_node's ticks come late, so a loaded machine slows the tip
    # (0.0093 for 0.01 m/s in the parallel phase at 3 workers); fitting the setpoints' stamps
    # instead would check teleop_node's grid, not that the robot moves at the commanded speed
    'snake_planner/test/test_teleop_node.py::'
    'test_constant_twist_moves_the_tip_at_the_commanded_speed': 'tip speed over wall time',
    # setpoint gaps of the real planner_node process while requests pre-empt its motion
    # (3 periods at 100 Hz): 42.6 and 220.7 ms gaps in the parallel phase of two fresh-clone
    # runs once its threads were no longer reniced by default (thread_nice 0)
    'test/test_streaming.py::test_fifty_preempting_requests_never_pause_the_stream':
        'real-time margins',
    # the same gap bound (3 periods) on the stop streamed after /joint_states are cut: a
    # 340 ms gap in a parallel phase at load (the probe, reading a KEEP_LAST 10 stream,
    # starved; or the stream thread)
    'test/test_streaming.py::test_joint_states_cut_mid_motion_stream_a_stop_to_rest_and_one_error':
        'real-time margins',
    # Ctrl-C must land while the demo's study runs (about 13 s after its 'plan through' line);
    # twice in fresh-clone runs' parallel phase the demo finished first and exited 0 (open:
    # docs/known_limits.md)
    'test/test_demo.py::test_ctrl_c_stops_every_node_and_leaves_a_valid_recording':
        'a signal inside a time window',
}

#: The serial tests that load the machine themselves (several node processes started at
#: once, thousands of messages a second, or kill -9 and restarts), and the one a loaded machine
#: fails soonest: the serial phase runs on two workers, and these go to one of them, one after
#: another (one work unit of conftest.py's scheduler), so that no two of them overlap; each
#: other serial test may run beside one of them.
SERIAL_HEAVY = (
    'test/test_system_recorder_stress.py',
    'test/test_reliability_restarts.py',
    'test/test_demo.py::test_ctrl_c_stops_every_node_and_leaves_a_valid_recording',
    # beside the demo's start of seven nodes the robot's tip went 0.0091 for 0.01 m/s (5 %)
    'snake_planner/test/test_teleop_node.py::'
    'test_constant_twist_moves_the_tip_at_the_commanded_speed',
)

#: Files whose tests use no ROS at all: linters, the kinematics, dynamics and planning cores,
#: property tests on them. In their phase ('compute') conftest.py makes starting an rclpy
#: context or a node process fail, so a test added to one of these files that needs ROS fails
#: there instead of quietly running at idle priority (then move it to another file).
COMPUTE = (
    'snake_description/test/test_description_flake8.py',
    'snake_description/test/test_description_paths.py',
    'snake_description/test/test_description_pep257.py',
    'snake_description/test/test_description_types.py',
    'snake_description/test/test_kinematics.py',
    'snake_description/test/test_urdf_and_model.py',
    'snake_dynamics/test/test_dynamics_core.py',
    'snake_dynamics/test/test_dynamics_flake8.py',
    'snake_dynamics/test/test_dynamics_pep257.py',
    'snake_dynamics/test/test_dynamics_tracker.py',
    'snake_kinematics/test/test_compiled_kernel.py',
    'snake_kinematics/test/test_dls_kernel.py',
    'snake_kinematics/test/test_fast_paths.py',
    'snake_kinematics/test/test_geometric_ik.py',
    'snake_kinematics/test/test_kernel_warm_up.py',
    'snake_kinematics/test/test_kinematics_flake8.py',
    'snake_kinematics/test/test_kinematics_pep257.py',
    'snake_msgs_bridge/test/test_bridge_markers.py',
    'snake_msgs_bridge/test/test_bridge_trajectory.py',
    'snake_msgs_bridge/test/test_cdr_trajectory.py',
    'snake_msgs_bridge/test/test_conversions.py',
    'snake_msgs_bridge/test/test_msgs_bridge_flake8.py',
    'snake_msgs_bridge/test/test_msgs_bridge_pep257.py',
    'snake_msgs_bridge/test/test_node_inputs.py',
    'snake_msgs_bridge/test/test_recording_core.py',
    'snake_msgs_bridge/test/test_replay_compare.py',
    'snake_msgs_bridge/test/test_urdf_kinematics.py',
    'snake_planner/test/test_pchip.py',
    'snake_planner/test/test_planner_collision.py',
    'snake_planner/test/test_planner_compiled.py',
    'snake_planner/test/test_planner_core.py',
    'snake_planner/test/test_planner_flake8.py',
    'snake_planner/test/test_planner_obstacles.py',
    'snake_planner/test/test_planner_pep257.py',
    'snake_planner/test/test_planner_smooth.py',
    'snake_planner/test/test_planner_state.py',
    'snake_planner/test/test_smooth_structure.py',
    'snake_planner/test/test_teleop_compiled.py',
    'snake_planner/test/test_teleop_core.py',
    'snake_viewer/test/test_scene_shapes.py',
    'snake_viewer/test/test_viewer_flake8.py',
    'snake_viewer/test/test_viewer_pep257.py',
    'test/test_bench_record.py',
    'test/test_demo_analysis.py',
    'test/test_launch_file.py',
    'test/test_phases.py',
    'test/test_readme_tables.py',
    'test/test_recordings_readable.py',
    'test/test_reliability_safety.py',
    'test/test_repo_flake8.py',
    'test/test_repo_pep257.py',
    'test/test_teleop_clutch.py',
    'test/test_teleop_launch.py',
    'test/test_teleop_property.py',
    'test/test_teleop_regressions.py',
    'test/test_teleop_robot_tracking.py',
)

#: Files that take longest, handed to the workers first in their phase (longest-first
#: packing keeps one late long file from being the tail of the parallel phase or the compute
#: lane). Order only; nothing skipped.
LONG_FIRST = (
    'snake_kinematics/test/test_geometric_ik.py',
    'test/test_replay_bags.py',
    'test/test_reliability_fuzz_motion.py',
    'test/test_demo.py',
    'test/test_parameters_live.py',
    'test/test_multi_host.py',
    'test/test_teleop_property.py',
    'test/test_viewer_page.py',
    'test/test_reliability_fuzz_queries.py',
    'test/test_reliability_safety.py',
    'test/test_startup_errors.py',
    'test/test_reliability_fuzz_bridge.py',
    'snake_planner/test/test_planner_nodes.py',
)


def serial_files() -> list:
    """Return the files that hold the tests of SERIAL, sorted, each once."""
    return sorted({key.split('::', 1)[0] for key in SERIAL})


def serial_reason(nodeid: str) -> str | None:
    """Return why a test runs in the serial phase (its file's or its own SERIAL entry), or None."""
    return SERIAL.get(nodeid.split('::', 1)[0]) or SERIAL.get(nodeid.split('[', 1)[0])


def serial_heavy(nodeid: str) -> bool:
    """Return whether a serial test is one of SERIAL_HEAVY (its file's or its own entry)."""
    return nodeid.split('::', 1)[0] in SERIAL_HEAVY or nodeid.split('[', 1)[0] in SERIAL_HEAVY


def phase_of(nodeid: str) -> str:
    """Return 'serial', 'compute' or 'parallel': the phase of `./snake test` that runs a test."""
    if serial_reason(nodeid):
        return 'serial'
    return 'compute' if nodeid.split('::', 1)[0] in COMPUTE else 'parallel'


if __name__ == '__main__':
    import sys
    print(' '.join(sorted(COMPUTE) if sys.argv[1:] == ['compute'] else serial_files()))
