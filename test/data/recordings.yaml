# written by test/data/make_recordings.py; do not edit by hand
ik_queries:
  file: ik_queries.mcap
  ignore_fields: []
  ignore_keys:
  - solve_time_us
  nodes:
  - executable: ik_node
    package: snake_kinematics
    params: {}
  queries:
    /snake/ik/request:
    - /snake/ik/solution
    - /snake/ik/status
  state: []
plan_scene:
  file: plan_scene.mcap
  ignore_fields:
  - message
  ignore_keys:
  - planning_time_s
  - request_seq
  - start
  nodes:
  - executable: obstacle_node
    package: snake_planner
    params:
      scene: default
  - executable: planner_node
    package: snake_planner
    params: {}
  queries:
    /snake/obstacles/update:
    - /snake/obstacles/status
    /snake/plan/request:
    - /snake/plan/trajectory
    - /snake/plan/status
  state:
  - /joint_states
torque_queries:
  file: torque_queries.mcap
  ignore_fields: []
  ignore_keys:
  - compute_time_us
  nodes:
  - executable: torque_node
    package: snake_dynamics
    params: {}
  queries:
    /snake/dynamics/request:
    - /snake/dynamics/torques
    - /snake/dynamics/status
  state: []
