/**/description_node:  # any namespace (launch namespace:=, --ros-args -r __ns:=)
  ros__parameters:
    # Robot YAML; empty uses the built-in share/snake_description/config/snake.yaml.
    model_file: ''
