"""
The robot model: `config/snake.yaml` loaded into one frozen object.

Everything numeric about the robot (DH rows, limits, inertias, rotor, mount, link radius)
comes from here; no other module repeats those numbers. Units are SI throughout:
metres, radians, kilograms, kg*m^2, seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

PRISMATIC = 'prismatic'
REVOLUTE = 'revolute'


def default_model_path() -> Path:
    """Path of the built-in robot YAML (installed share dir, else the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = Path(get_package_share_directory('snake_description')) / 'config' / 'snake.yaml'
        if shared.is_file():
            return shared
    except (ImportError, LookupError, ValueError):
        pass
    return Path(__file__).resolve().parent.parent / 'config' / 'snake.yaml'


@dataclass(frozen=True)
class RobotModel:
    """
    The P5R robot.

    Arrays are read-only; index j follows `joint_names`.

    dh_theta, dh_d, dh_a, dh_alpha: standard DH constants per joint (rad, m, m, rad);
        a prismatic joint adds q to d, a revolute joint adds q to theta.
    lower, upper: position limits (m or rad); velocity_limit (m/s or rad/s);
        acceleration_limit (m/s^2 or rad/s^2).
    masses (kg); coms (n, 3): CoM in DH frame i (m); inertias (n, 3, 3): about the CoM,
        axes of frame i (kg*m^2).
    mount_xyz, mount_rpy: world -> base_link fixed transform (m, rad).
    gravity_world: (3,) m/s^2 in world; link_radius, clearance_margin (m).
    rotor_inertia (kg*m^2), gear_ratio (-): armature per joint is gear_ratio^2 * rotor_inertia.
    """

    name: str
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    dh_theta: np.ndarray
    dh_d: np.ndarray
    dh_a: np.ndarray
    dh_alpha: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray
    masses: np.ndarray
    coms: np.ndarray
    inertias: np.ndarray
    mount_xyz: np.ndarray
    mount_rpy: np.ndarray
    gravity_world: np.ndarray
    link_radius: float
    clearance_margin: float
    rotor_inertia: float
    gear_ratio: float

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def is_prismatic(self) -> np.ndarray:
        """Boolean mask over joints, True for prismatic ones."""
        return np.array([t == PRISMATIC for t in self.joint_types])

    @property
    def armature(self) -> np.ndarray:
        """Reflected rotor inertia on each joint, k_r^2 * I_m (kg*m^2 or kg)."""
        return np.full(self.n_joints, self.gear_ratio ** 2 * self.rotor_inertia)

    @property
    def world_R_base(self) -> np.ndarray:
        """Rotation of base_link in world (3x3), from the mount rpy."""
        return rpy_to_matrix(self.mount_rpy)

    @property
    def gravity_base(self) -> np.ndarray:
        """Gravity expressed in base_link (m/s^2)."""
        return self.world_R_base.T @ self.gravity_world

    def index(self, name: str) -> int:
        """Index of a joint by name; raises KeyError with the known names."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(
                f'unknown joint {name!r}; joints are {list(self.joint_names)}') from None

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Return True where every joint of q (..., n) lies in [lower - tol, upper + tol]."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)


def rpy_to_matrix(rpy) -> np.ndarray:
    """Rotation matrix of fixed-axis roll, pitch, yaw (URDF convention: R = Rz Ry Rx)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _frozen(values, shape=None) -> np.ndarray:
    a = np.array(values, dtype=float)
    if shape is not None and a.shape != shape:
        raise ValueError(f'expected shape {shape}, got {a.shape}')
    a.setflags(write=False)
    return a


def _inertia_matrix(ixx, iyy, izz, ixy, ixz, iyz) -> np.ndarray:
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def model_from_dict(doc: dict) -> RobotModel:
    """Build a RobotModel from the parsed YAML document; raises ValueError when malformed."""
    if not isinstance(doc, dict):
        raise ValueError('a robot model is a YAML mapping (name, joints, links, mount, ...); '
                         f'this one holds a {type(doc).__name__}')
    try:
        return _model_from_mapping(doc)
    except (KeyError, TypeError, IndexError) as e:
        raise ValueError(f'malformed robot model: {type(e).__name__} {e}') from None


def _model_from_mapping(doc: dict) -> RobotModel:
    joints, links = doc['joints'], doc['links']
    if len(joints) != len(links):
        raise ValueError(f'{len(joints)} joints but {len(links)} links in the model')
    for j in joints:
        if j['type'] not in (PRISMATIC, REVOLUTE):
            raise ValueError(f"joint {j['name']}: unknown type {j['type']!r}")
    n = len(joints)
    lim = [j['limits'] for j in joints]
    model = RobotModel(
        name=str(doc['name']),
        joint_names=tuple(j['name'] for j in joints),
        joint_types=tuple(j['type'] for j in joints),
        dh_theta=_frozen([j['dh']['theta'] for j in joints]),
        dh_d=_frozen([j['dh']['d'] for j in joints]),
        dh_a=_frozen([j['dh']['a'] for j in joints]),
        dh_alpha=_frozen([j['dh']['alpha'] for j in joints]),
        lower=_frozen([x['lower'] for x in lim]),
        upper=_frozen([x['upper'] for x in lim]),
        velocity_limit=_frozen([x['velocity'] for x in lim]),
        acceleration_limit=_frozen([x['acceleration'] for x in lim]),
        masses=_frozen([k['mass'] for k in links]),
        coms=_frozen([k['com'] for k in links], (n, 3)),
        inertias=_frozen([_inertia_matrix(*k['inertia']) for k in links], (n, 3, 3)),
        mount_xyz=_frozen(doc['mount']['xyz'], (3,)),
        mount_rpy=_frozen(doc['mount']['rpy'], (3,)),
        gravity_world=_frozen(doc['gravity_world'], (3,)),
        link_radius=float(doc['link_radius']),
        clearance_margin=float(doc['clearance_margin']),
        rotor_inertia=float(doc['rotor']['inertia']),
        gear_ratio=float(doc['rotor']['gear_ratio']),
    )
    if np.any(model.lower > model.upper):
        raise ValueError('a joint has lower limit above its upper limit')
    if np.any(model.velocity_limit <= 0) or np.any(model.acceleration_limit <= 0):
        raise ValueError('velocity and acceleration limits must be positive')
    return model


def load_model(path: str | Path | None = None) -> RobotModel:
    """Load the robot from a YAML file (default: the built-in `snake.yaml`)."""
    path = Path(path) if path is not None else default_model_path()
    with open(path, encoding='utf-8') as f:
        return model_from_dict(yaml.safe_load(f))


@lru_cache(maxsize=1)
def default_model() -> RobotModel:
    """Return the built-in robot, loaded once per process."""
    return load_model()
