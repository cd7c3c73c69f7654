# A robot YAML with a syntax error (test/test_startup_errors.py)
joints: [1, 2
