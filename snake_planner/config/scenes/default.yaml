# The default scene: five obstacles around the paper's benchmark circle (docs/robot.md, Eq. 26),
# the situation of the paper's Fig. 10. The naive pose (branch +1, elbows (+1, -1), h = 0,
# the mid-point P_R4 on the chord) hits at least two of them along the circle; the planner
# avoids them inside the IK family. Poses in base_link: xyz (m), rpy (rad). Sizes in m.
frame: base_link
ns: scene
obstacles:
  - {id: 1, name: liver, type: sphere, radius: 0.012, xyz: [0.165, 0.0, 0.052]}
  - {id: 2, name: rib, type: box, size: [0.03, 0.05, 0.01], xyz: [0.075, 0.015, 0.174], rpy: [0.0, 0.0, 0.0]}
  - {id: 3, name: vessel, type: cylinder, radius: 0.004, length: 0.06, xyz: [0.25, 0.02, 0.08], rpy: [1.5707963267948966, 0.0, 0.0]}
  - {id: 4, name: node, type: mesh, xyz: [0.2, 0.075, 0.16], rpy: [0.0, 0.0, 0.0],
     vertices: [[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.02]],
     faces: [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]}
  - {id: 5, name: tumor, type: sphere, radius: 0.01, xyz: [0.19, -0.045, 0.11]}
