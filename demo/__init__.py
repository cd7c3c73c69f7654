"""The main job, `./snake demo`: real nodes, started as their own processes."""
