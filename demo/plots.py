"""
The report's figures (PNG, matplotlib Agg): the paper's Figs.

7/10, 8 and 9, and the clearance over time. Inputs are the arrays of demo.results; lengths in
base_link metres, drawn in millimetres.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 110
JOINT_LABELS = ('d (insertion)', 'φ (plane)', 'θ1', 'θ2', 'θ3', 'θ4')


def _unit_sphere(n=12):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    return np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)


def _draw_obstacle(ax, kind, pose, dims, vertices, faces):
    R, p = pose[:3, :3], pose[:3, 3]

    def world(local):
        return (local @ R.T + p) * 1e3

    style = {'color': 'tab:red', 'alpha': 0.25, 'linewidth': 0.4}
    if kind == 'sphere':
        pts = world(_unit_sphere() * dims[0])
        ax.plot_wireframe(pts[..., 0], pts[..., 1], pts[..., 2], **style)
    elif kind == 'cylinder':
        u, z = np.meshgrid(
            np.linspace(0, 2 * np.pi, 16), np.linspace(-dims[1] / 2, dims[1] / 2, 4))
        pts = world(np.stack([dims[0] * np.cos(u), dims[0] * np.sin(u), z], axis=-1))
        ax.plot_wireframe(pts[..., 0], pts[..., 1], pts[..., 2], **style)
    else:
        if kind == 'box':
            corners = np.array([
                [x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * dims / 2
            edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
                     if bin(a ^ b).count('1') == 1]
        else:
            corners = np.asarray(vertices)
            edges = {tuple(sorted((f[i], f[(i + 1) % 3]))) for f in faces for i in range(3)}
        pts = world(corners)
        for a, b in edges:
            ax.plot(*pts[[a, b]].T, color='tab:red', alpha=0.6, linewidth=0.8)


def poses_3d(path: Path, title: str, joint_points: np.ndarray, targets: np.ndarray,
             reached: np.ndarray, obstacles=()) -> None:
    """
    Plot the robot poses at the via-points, the desired and reached tips and the obstacles.

    Robot poses (joint_points (K, 7, 3) m) at the via-points, desired vs reached tips, and the
    obstacles (objects with kind, pose, dims, vertices, faces).
    """
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection='3d')
    for o in obstacles:
        _draw_obstacle(ax, o.kind, o.pose, o.dims, o.vertices, o.faces)
    for k, pts in enumerate(joint_points):
        ax.plot(*(pts * 1e3).T, '-o', color=plt.cm.viridis(k / max(1, len(joint_points) - 1)),
                markersize=2, linewidth=1, alpha=0.8)
    ax.scatter(*(targets * 1e3).T, color='tab:blue', s=14, label='desired via-points')
    ok = np.all(np.isfinite(reached), axis=1)
    ax.scatter(*(reached[ok] * 1e3).T, color='tab:red', marker='x', s=14,
               label='reached (FK of IK)')
    # equal scale on all axes, so spheres look like spheres
    pts = np.concatenate([joint_points.reshape(-1, 3), targets]) * 1e3
    centre, half = (pts.max(0) + pts.min(0)) / 2, (pts.max(0) - pts.min(0)).max() / 2 * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=-75)
    ax.set_xlabel('x (mm)')
    ax.set_ylabel('y (mm)')
    ax.set_zlabel('z (mm)')
    ax.set_title(title)
    ax.legend(loc='upper left', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def motion_profiles(path: Path, cases) -> None:
    """Joint positions, velocities and accelerations over time, one row per case (Fig. 9)."""
    fig, axes = plt.subplots(len(cases), 3, figsize=(13, 3.2 * len(cases)), squeeze=False)
    for row, m in zip(axes, cases):
        for ax, data, name in zip(row, (m.q, m.qd, m.qdd),
                                  ('position (m, rad)', 'velocity (m/s, rad/s)',
                                   'acceleration (m/s², rad/s²)')):
            for j in range(data.shape[1]):
                ax.plot(m.t, data[:, j], label=JOINT_LABELS[j], linewidth=1)
            ax.set_title(f'n = {m.n}: {name}', fontsize=9)
            ax.set_xlabel('t (s)')
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def torques(path: Path, case) -> None:
    """Joint efforts along a trajectory: the first two joints, then the four bends (Fig. 8)."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4))
    a.plot(case.t, case.effort[:, 0], label='insertion (N)')
    a.plot(case.t, case.effort[:, 1], label='plane (N·m)')
    for j in range(2, case.effort.shape[1]):
        b.plot(case.t, case.effort[:, j] * 1e3, label=f'{JOINT_LABELS[j]} (mN·m)')
    a.set_title(f'n = {case.n}: first two joints')
    b.set_title(f'n = {case.n}: bend joints')
    for ax in (a, b):
        ax.set_xlabel('t (s)')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def clearance(path: Path, cases, margin: float) -> None:
    """Nearest link-obstacle distance of the executed motion against the margin."""
    fig, ax = plt.subplots(figsize=(9, 3.8))
    for m in cases:
        t = m.executed_t - m.executed_t[0]
        ax.plot(t, m.clearance_m * 1e3, label=f'n = {m.n}', linewidth=1)
    ax.axhline(
        margin * 1e3, color='tab:red', linestyle='--', label=f'margin {margin * 1e3:.1f} mm')
    ax.set_xlabel('t since start of the case (s)')
    ax.set_ylabel('clearance (mm)')
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
