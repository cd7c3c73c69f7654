/**/viewer:
  ros__parameters:
    # The page: http://<host>:<port>/ (localhost only by default).
    host: 127.0.0.1
    port: 8080
    # Clearance margin (m) drawn around each obstacle; the planner's and teleop's default.
    clearance_margin: 0.002
    # The stop button's type: match teleop_node's `stamped`.
    stamped: false
    # Most joint states drawn per second (the latest each time).
    display_rate: 60.0
    refresh_rate: 5.0
