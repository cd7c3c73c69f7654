"""The P5R snake robot: its model (one YAML), generated URDF and forward kinematics."""
from .kinematics import frame_poses, joint_positions, tip_position
from .model import default_model, load_model, RobotModel

__all__ = ['RobotModel', 'default_model', 'load_model', 'frame_poses', 'joint_positions',
           'tip_position']
