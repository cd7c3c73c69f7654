/**/teleop_node:  # any namespace (launch namespace:=, --ros-args -r __ns:=)
  ros__parameters:
    rate_hz: 100.0
    stamped: false
    speed_scale: 1.0
    max_tip_speed: 0.02
    tip_acceleration: 0.5
    command_timeout: 0.1
    margin: -1.0
    target_tolerance: 1.0e-05
    react_immediately: true
    status_period: 0.5
    motion_scale: 0.2
    tremor_cutoff_hz: 4.0
    require_obstacles: false
    joint_state_timeout: 0.0
