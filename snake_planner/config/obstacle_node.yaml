obstacle_node:
  ros__parameters:
    scene: default
