/**/robot_node:  # any namespace (launch namespace:=, --ros-args -r __ns:=)
  ros__parameters:
    # Robot YAML; empty uses the built-in share/snake_description/config/snake.yaml.
    model_file: ''
    # kinematic: track the setpoint within the position/velocity/acceleration limits.
    # dynamic: computed-torque control of the forward dynamics (ABA) at physics_rate.
    mode: kinematic
    publish_rate: 100.0        # Hz, /joint_states
    physics_rate: 1000.0       # Hz, minimum control/integration rate in dynamic mode
    initial_positions: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # m, rad (model joint order)
    # velocity_limits / acceleration_limits / gravity_world default to the model's (omit to keep them).
    kp: 900.0                  # 1/s^2, computed-torque position gain
    kd: 60.0                   # 1/s, computed-torque velocity gain
    plant_substeps: 4          # ABA sub-steps per control step
    velocity_timeout: 0.1      # s a command velocity moves the setpoint on
