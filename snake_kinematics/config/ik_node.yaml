/**/ik_node:  # any namespace (launch namespace:=, --ros-args -r __ns:=)
  ros__parameters:
    # Robot YAML; empty uses the built-in share/snake_description/config/snake.yaml.
    model_file: ''
    # 'free': the insertion joint is a free variable inside its range (the seed's insertion
    # is kept when a family member is admissible there, else its range is searched);
    # 'held': the insertion is held at insertion_value (m).
    insertion_mode: free
    insertion_value: 0.0
    # Seed used until /joint_states arrives (ordered insertion, plane, bend_1..bend_4).
    seed: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # Without /joint_states, seed each request with the previous answer (path continuity).
    seed_from_last_solution: false
    # Largest accepted position error of an answer (m).
    tolerance_m: 1.0e-9
    # Damped-least-squares refinement where no geometric family member is in limits.
    dls_fallback: true
    # weights: joint-distance weights; default 1/v_max^2 from the robot YAML
    # (insertion 1e4 s^2/m^2, revolute 0.25 s^2/rad^2), so the distance is seconds^2.
