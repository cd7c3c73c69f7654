/**/obstacle_node:  # any namespace (launch namespace:=, --ros-args -r __ns:=)
  ros__parameters:
    scene: default
