description_node:
  ros__parameters:
    # Robot YAML; empty uses the built-in share/snake_description/config/snake.yaml.
    model_file: ''
