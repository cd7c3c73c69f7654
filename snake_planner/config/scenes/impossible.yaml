# A ball swallowing the first point of the paper circle (0.222, 0.020, 0.130) m: no IK
# candidate of that via-point keeps the margin, so the planner must fail and say where.
frame: base_link
ns: scene
obstacles:
  - {id: 1, name: wall, type: sphere, radius: 0.02, xyz: [0.2222, 0.02, 0.13]}
