# No obstacles: planning reduces to the smoothest in-limit IK choice per via-point.
frame: base_link
ns: scene
obstacles: []
