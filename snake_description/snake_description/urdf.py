"""
URDF generated from the RobotModel, and the pinocchio model built from it.

Layout: `world` -(fixed mount)-> `base_link` (DH frame 0). For joint i (named as in the
model) the URDF joint moves `link_<i>_proximal` about/along its z axis; a fixed joint then
applies the DH constant part Tz(d)·Tx(a)·Rx(alpha) to reach `link_<i>`, which *is* DH frame i.
Inertials (the paper's Table 1) sit on `link_<i>` in frame i, so they need no conversion.
Collision and visual geometry are capsules (a cylinder with two end spheres) along each link.
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from .model import PRISMATIC, RobotModel


def link_name(i: int) -> str:
    """URDF link that is DH frame i (i = 1..n); frame 0 is `base_link`."""
    return f'link_{i}'


def _f(x: float) -> str:
    return repr(float(x))


def _vec(v) -> str:
    return ' '.join(_f(x) for x in v)


def _capsule(tag: str, start: np.ndarray, end: np.ndarray, radius: float) -> list[str]:
    """Cylinder from start to end plus end spheres, in the link frame."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    if length < 1e-12:
        return []
    u = axis / length
    # Rotation taking z to u, as rpy (roll about x, then pitch about y).
    pitch = np.arctan2(np.hypot(u[0], u[1]), u[2])
    yaw = np.arctan2(u[1], u[0])
    mid = (start + end) / 2
    body = '<material name="snake_grey"/>' if tag == 'visual' else ''
    out = [f'    <{tag}><origin xyz="{_vec(mid)}" rpy="0 {_f(pitch)} {_f(yaw)}"/>'
           f'<geometry><cylinder radius="{_f(radius)}" '
           f'length="{_f(length)}"/></geometry>{body}</{tag}>']
    for p in (start, end):
        out.append(f'    <{tag}><origin xyz="{_vec(p)}" rpy="0 0 0"/>'
                   f'<geometry><sphere radius="{_f(radius)}"/></geometry>{body}</{tag}>')
    return out


def link_segment(model: RobotModel, i: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Start and end of link i (1..n) in DH frame i at its zero configuration (m).

    The link runs from the origin of frame i-1 to the origin of frame i. For a prismatic
    link the zero-offset length is used (the URDF geometry cannot stretch; the collision
    core uses the true, q-dependent segment).
    """
    j = i - 1
    ca, sa = np.cos(model.dh_alpha[j]), np.sin(model.dh_alpha[j])
    # Origin of frame i-1 seen from frame i: -(Rx(alpha)^T (a, 0, 0) + Rx(alpha)^T (0, 0, d)).
    d, a = model.dh_d[j], model.dh_a[j]
    start = -np.array([a, d * sa, d * ca])
    return start, np.zeros(3)


def generate_urdf(model: RobotModel) -> str:
    """Return the robot as a URDF string (SI units, base_link = DH frame 0)."""
    lines = ['<?xml version="1.0"?>', f'<robot name={quoteattr(model.name)}>',
             '  <material name="snake_grey"><color rgba="0.6 0.6 0.65 1"/></material>',
             '  <link name="world"/>', '  <link name="base_link"/>',
             '  <joint name="world_to_base" type="fixed"><parent link="world"/><child '
             f'link="base_link"/><origin xyz="{_vec(model.mount_xyz)}" '
             f'rpy="{_vec(model.mount_rpy)}"/></joint>']
    parent = 'base_link'
    for j, name in enumerate(model.joint_names):
        i = j + 1
        proximal, distal = f'{link_name(i)}_proximal', link_name(i)
        kind = 'prismatic' if model.joint_types[j] == PRISMATIC else 'revolute'
        lines.append(f'  <link name="{proximal}"/>')
        lines.append(
            f'  <joint name={quoteattr(name)} type="{kind}"><parent link="{parent}"/><child '
            f'link="{proximal}"/><origin xyz="0 0 0" rpy="0 0 {_f(model.dh_theta[j])}"/><axis '
            f'xyz="0 0 1"/><limit lower="{_f(model.lower[j])}" upper="{_f(model.upper[j])}" '
            f'velocity="{_f(model.velocity_limit[j])}" effort="1000"/></joint>')
        inertia = model.inertias[j]
        start, end = link_segment(model, i)
        lines.append(f'  <link name="{distal}">')
        lines.append(f'    <inertial><origin xyz="{_vec(model.coms[j])}" rpy="0 0 0"/>'
                     f'<mass value="{_f(model.masses[j])}"/>'
                     f'<inertia ixx="{_f(inertia[0, 0])}" ixy="{_f(inertia[0, 1])}" '
                     f'ixz="{_f(inertia[0, 2])}" iyy="{_f(inertia[1, 1])}" '
                     f'iyz="{_f(inertia[1, 2])}" izz="{_f(inertia[2, 2])}"/></inertial>')
        for tag in ('visual', 'collision'):
            lines += _capsule(tag, start, end, model.link_radius)
        lines.append('  </link>')
        lines.append(
            f'  <joint name="{distal}_dh" type="fixed"><parent link="{proximal}"/><child '
            f'link="{distal}"/><origin xyz="{_f(model.dh_a[j])} 0 {_f(model.dh_d[j])}" '
            f'rpy="{_f(model.dh_alpha[j])} 0 0"/></joint>')
        parent = distal
    lines.append('</robot>')
    return '\n'.join(lines) + '\n'


def build_pinocchio_model(model: RobotModel):
    """
    Build the pinocchio.Model of the generated URDF.

    pinocchio.Model from the generated URDF, fixed base at `world`, with rotor armature (k_r^2 *
    I_m per joint) and world gravity. Returns the model; make data with createData().
    """
    import pinocchio as pin

    pmodel = pin.buildModelFromXML(generate_urdf(model))
    for j, name in enumerate(model.joint_names):
        jid = pmodel.getJointId(name)
        pmodel.armature[pmodel.joints[jid].idx_v] = model.armature[j]
    pmodel.gravity.linear = np.array(model.gravity_world, dtype=float)
    return pmodel
