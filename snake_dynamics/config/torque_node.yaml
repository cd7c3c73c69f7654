/**/torque_node:  # any namespace (launch namespace:=, --ros-args -r __ns:=)
  ros__parameters:
    # Robot YAML; empty uses the built-in share/snake_description/config/snake.yaml.
    model_file: ''
    # Include the rotor coupling (gyroscopic) terms of the paper's Eqs. 16-19 beyond the armature.
    rotor_coupling: true
    # Wrench the tip exerts on the environment, base_link: fx, fy, fz (N), mx, my, mz (N*m).
    tip_wrench: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # Most requests waiting (and the request/answer history depth); beyond it the oldest
    # waiting request gets an ERROR status with reason 'shed' (read-only, 1..100000).
    queue_depth: 1000
    # gravity_world (m/s^2, world frame) defaults to the model's (omit to keep it).
