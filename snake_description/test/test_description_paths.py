"""The paper circle against docs/robot.md's numbers, typed independently."""
import numpy as np
from snake_description.paths import paper_cases, paper_circle


def test_circle_matches_robot_md():
    pts = paper_circle(100)
    assert pts.shape == (100, 3)
    c = np.array([0.190, 0.020, 0.130])
    np.testing.assert_allclose(np.linalg.norm(pts - c, axis=1), np.sqrt(10) / 100, rtol=1e-12)
    # the plane's normal is z tilted 30 degrees about x
    normal = np.array([0.0, -np.sin(np.pi / 6), np.cos(np.pi / 6)])
    np.testing.assert_allclose((pts - c) @ normal, 0.0, atol=1e-15)
    np.testing.assert_allclose(pts[0], c + [np.sqrt(10) / 100, 0, 0], atol=1e-15)
    assert paper_cases() == (100, 10, 20)
