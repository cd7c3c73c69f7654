# Ten obstacles around the paper circle: the default five plus five more that close off
# most of the family (fewer clear candidates per via-point, branch and elbow switches).
frame: base_link
ns: scene
obstacles:
  - {id: 1, name: liver, type: sphere, radius: 0.012, xyz: [0.165, 0.0, 0.052]}
  - {id: 2, name: rib, type: box, size: [0.03, 0.05, 0.01], xyz: [0.075, 0.015, 0.174]}
  - {id: 3, name: vessel, type: cylinder, radius: 0.004, length: 0.06, xyz: [0.25, 0.02, 0.08], rpy: [1.5707963267948966, 0.0, 0.0]}
  - {id: 4, name: node, type: mesh, xyz: [0.2, 0.075, 0.16],
     vertices: [[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.02]],
     faces: [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]}
  - {id: 5, name: tumor, type: sphere, radius: 0.01, xyz: [0.19, -0.045, 0.11]}
  - {id: 6, name: duct, type: cylinder, radius: 0.003, length: 0.05, xyz: [0.12, 0.02, 0.2], rpy: [1.5707963267948966, 0.0, 0.0]}
  - {id: 7, name: cyst, type: sphere, radius: 0.008, xyz: [0.14, 0.06, 0.09]}
  - {id: 8, name: bone, type: box, size: [0.02, 0.02, 0.04], xyz: [0.26, -0.03, 0.15], rpy: [0.0, 0.3, 0.2]}
  - {id: 9, name: nerve, type: cylinder, radius: 0.002, length: 0.08, xyz: [0.12, -0.03, 0.14], rpy: [0.0, 1.5707963267948966, 0.0]}
  - {id: 10, name: nodule, type: sphere, radius: 0.006, xyz: [0.1, 0.04, 0.06]}
