/**/planner_node:  # any namespace (launch namespace:=, --ros-args -r __ns:=)
  ros__parameters:
    rate_hz: 100.0
    speed_scale: 1.0
    n_h: 12
    insertion: -1.0
    sample_dt: 0.01
    max_via_points: 1000
    resume_tolerance: 0.5
    joint_state_timeout: 0.5
    require_obstacles: true
    profile: stop_at_via_points
