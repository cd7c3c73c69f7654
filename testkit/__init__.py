"""
Checkers and drivers the tests and the benchmarks share, imported from the repository root.

- safety_oracle: the independent safety checker (pinocchio FK, coal distances, finite
  differences), sharing nothing with the code it checks;
- flood: a query flood at a fixed rate with every answer accounted for;
- teleop_scenarios: random teleoperation scenarios checked by the oracle.

pytest puts the repository root on sys.path (its conftest.py); `./snake bench NAME` runs
bench/NAME.py as the module bench.NAME from the root.
"""
