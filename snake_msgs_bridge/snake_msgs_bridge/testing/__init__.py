"""
Test and measurement tooling of the stack: no node needs it at run time.

- probe: a client node with its own rclpy Context (publish, collect, spin until);
- isolation: a leased ROS_DOMAIN_ID, localhost-only discovery, node processes;
- machine: the machine a measurement ran on, in one line;
- replay: recorded queries fed to fresh nodes, answers compared (the replay tests).

Tests, benchmarks and the demo import these modules by name
(e.g. snake_msgs_bridge.testing.probe); docs/reliability.md describes the isolation.
"""
