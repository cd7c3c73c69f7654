# The paper's benchmark path (Section 4, Eq. 26, read in centimetres; see docs/robot.md):
# a circle of radius sqrt(10) cm about the centre, its plane tilted about base x.
# Units: m, rad. Frame: base_link.
centre: [0.190, 0.020, 0.130]
radius: 0.031622776601683794
tilt_about_x: 0.5235987755982988
# The paper's three cases (number of via-points).
cases: [100, 10, 20]
