# The P5R snake robot (Omisore et al., Micromachines 2020, 11, 386), as defined in
# docs/robot.md. This file is the single source of truth for every number of the
# robot: the URDF, kinematics, dynamics, planner, tests and benchmarks all read it.
# Units: SI (m, rad, kg, kg*m^2, s). Standard DH, frame i at the distal end of link i.
name: snake_p5r

# Fixed world -> base_link transform: insertion axis (base z) horizontal.
mount:
  xyz: [0.0, 0.0, 0.0]
  rpy: [1.5707963267948966, 0.0, 0.0]
gravity_world: [0.0, 0.0, -9.81]   # m/s^2, in the world frame

# Link radius used for collision capsules (m) and the clearance margin kept to obstacles (m).
link_radius: 0.005
clearance_margin: 0.002

# Ordered joints. dh: theta offset (rad), d offset (m), a (m), alpha (rad).
# A prismatic joint adds q to d; a revolute joint adds q to theta.
joints:
  - name: insertion
    type: prismatic
    dh: {theta: 0.0, d: 0.100, a: 0.0, alpha: 0.0}
    limits: {lower: 0.0, upper: 0.002, velocity: 0.01, acceleration: 0.1}
  - name: plane
    type: revolute
    dh: {theta: 0.0, d: 0.0, a: 0.064, alpha: 1.5707963267948966}
    limits: {lower: -3.141592653589793, upper: 3.141592653589793, velocity: 2.0, acceleration: 10.0}
  - name: bend_1
    type: revolute
    dh: {theta: 0.0, d: 0.0, a: 0.064, alpha: 0.0}
    limits: {lower: -2.356194490192345, upper: 2.356194490192345, velocity: 2.0, acceleration: 10.0}
  - name: bend_2
    type: revolute
    dh: {theta: 0.0, d: 0.0, a: 0.064, alpha: 0.0}
    limits: {lower: -2.356194490192345, upper: 2.356194490192345, velocity: 2.0, acceleration: 10.0}
  - name: bend_3
    type: revolute
    dh: {theta: 0.0, d: 0.0, a: 0.064, alpha: 0.0}
    limits: {lower: -2.356194490192345, upper: 2.356194490192345, velocity: 2.0, acceleration: 10.0}
  - name: bend_4
    type: revolute
    dh: {theta: 0.0, d: 0.0, a: 0.064, alpha: 0.0}
    limits: {lower: -2.356194490192345, upper: 2.356194490192345, velocity: 2.0, acceleration: 10.0}

# The paper's Table 1 in SI. com: centre of mass in the link's DH frame i (m).
# inertia: about the CoM, axes parallel to frame i (kg*m^2): [ixx, iyy, izz, ixy, ixz, iyz].
links:
  - {mass: 0.01644, com: [0.00007, 0.00045, -0.00598], inertia: [1.8124e-5, 1.8130e-5, 9.58e-7, 3.9e-8, 4.55e-7, 1.20e-7]}
  - {mass: 0.02007, com: [0.00026, 0.00024, -0.01473], inertia: [6.487e-6, 6.504e-6, 1.141e-6, -4.0e-9, 2.89e-7, -2.59e-7]}
  - {mass: 0.00712, com: [0.00011, 0.00045, -0.01580], inertia: [1.690e-6, 1.691e-6, 4.39e-7, 2.0e-8, 4.3e-8, 8.0e-8]}
  - {mass: 0.00712, com: [0.00012, 0.00045, -0.02270], inertia: [1.688e-6, 1.690e-6, 4.40e-7, 3.2e-8, 8.1e-8, 5.3e-8]}
  - {mass: 0.00712, com: [0.00014, 0.00052, -0.02911], inertia: [1.689e-6, 1.690e-6, 4.38e-7, 3.1e-8, 6.4e-8, 4.2e-8]}
  - {mass: 0.00793, com: [0.00040, 0.00059, -0.03597], inertia: [2.312e-6, 2.309e-6, 4.91e-7, 8.0e-9, -6.2e-8, 1.43e-7]}

# DC micromotor on every joint: rotor inertia I_m (kg*m^2) and gear ratio k_r.
# Reflected inertia on each joint: k_r^2 * I_m (pinocchio armature).
rotor:
  inertia: 5.7e-9
  gear_ratio: 1.0
