"""An animation of a recorded run: the ship and the platform, one panel per controller, a few seconds
around the largest leg error (the geometry of :class:`mpmpc_recording.scene.PlatformScene`)."""
from __future__ import annotations

import shutil
from typing import Mapping

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from mpmpc_common.geometry import PlatformGeometry  # noqa: E402
from mpmpc_common.kinematics import base_pose_in_inertial  # noqa: E402
from mpmpc_recording.scene import DECK_SIZE_M, PlatformScene  # noqa: E402

LABELS = {'mpc': 'traditional MPC', 'mpmpc': 'MPMPC'}
FRAME_RATE_HZ = 20.0


def animation_window(logs: Mapping, settle_s: float, half_width_s: float = 2.5) -> tuple[int, int]:
    """Sample range [first, last) of ``half_width_s`` either side of the largest leg error after settling."""
    first_log = next(iter(logs.values()))
    t = first_log.t
    worst = np.full(t.size, -np.inf)
    for log in logs.values():
        err = np.abs(log.legs - log.reference).max(axis=1)
        worst = np.fmax(worst, np.where(log.t >= t[0] + settle_s, err, -np.inf))
    centre = int(np.nanargmax(worst))
    dt = t[1] - t[0]
    half = int(round(half_width_s / dt))
    return max(0, centre - half), min(t.size, centre + half)


def _deck_corners(roll: float, pitch: float, depth: float) -> np.ndarray:
    g_e, g_r_e = base_pose_in_inertial(roll, pitch, depth)
    x, y = DECK_SIZE_M[0] / 2, DECK_SIZE_M[1] / 2
    local = np.array([[x, y, -0.03], [-x, y, -0.03], [-x, -y, -0.03], [x, -y, -0.03]])
    return g_e + local @ g_r_e.T


def write_animation(logs: Mapping, params: Mapping, path: str) -> str:
    """Write the animation to ``path`` (.mp4 through ffmpeg; .gif, or .gif instead of .mp4 without ffmpeg).

    Returns the path written.
    """
    if path.endswith('.mp4') and shutil.which('ffmpeg') is None:
        path = path[:-4] + '.gif'
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    start, stop = animation_window(logs, params['sim.settle_s'])
    dt = params['timing.sample_time_s']
    step = max(1, int(round(1.0 / (FRAME_RATE_HZ * dt))))
    frames = list(range(start, stop, step))
    modes = list(logs)
    scenes = {m: PlatformScene(geometry, depth) for m in modes}
    fig = plt.figure(figsize=(5.0 * len(modes), 4.6))
    axes = {m: fig.add_subplot(1, len(modes), i + 1, projection='3d') for i, m in enumerate(modes)}
    fig.text(0.5, 0.03, 'legs: green on target, yellow 2.5 mm, red 5 mm or more off; dashed green: the level attitude',
             ha='center', fontsize=9)

    def draw(k: int):
        for mode, ax in axes.items():
            log = logs[mode]
            ax.cla()
            roll, pitch = log.truth[k]
            legs = log.legs[k]
            ax.add_collection3d(Poly3DCollection([_deck_corners(roll, pitch, depth)], color='#7b8794', alpha=0.5))
            if np.isfinite(legs).all():
                markers = {m.ns: m for m in scenes[mode].markers(roll, pitch, legs)}
                for ns, colour in (('lower_platform', '#404050'), ('upper_platform', '#b0b0c0')):
                    points = markers[ns].points
                    ax.add_collection3d(Poly3DCollection(points.reshape(-1, 3, 3), color=colour, alpha=0.9))
                leg = markers['legs']
                ax.add_collection3d(Line3DCollection(leg.points.reshape(6, 2, 3), colors=leg.colors[0::2],
                                                     linewidths=4))
                ghost = markers['level_attitude'].points
                ax.plot(ghost[:, 0], ghost[:, 1], ghost[:, 2], color='#22aa44', lw=1.2, ls='--')
            error_mm = np.nanmax(np.abs(log.legs[k] - log.reference[k])) * 1e3
            ax.set_title(f"{LABELS.get(mode, mode)}\nt = {log.t[k]:.2f} s, max leg error {error_mm:.2f} mm\n"
                         f"ship roll {np.degrees(roll):+.1f} deg, pitch {np.degrees(pitch):+.1f} deg", fontsize=9)
            ax.set_xlim(-1.0, 1.0)
            ax.set_ylim(-1.0, 1.0)
            ax.set_zlim(-0.4, 1.2)
            ax.set_box_aspect((1.0, 1.0, 0.8))
            ax.view_init(elev=18, azim=-60)
            ax.set_xticks([-1.0, 0.0, 1.0])
            ax.set_yticks([-1.0, 0.0, 1.0])
            ax.set_zticks([0.0, 0.5, 1.0])
            ax.set_xlabel('x [m]', fontsize=8)
            ax.set_ylabel('y [m]', fontsize=8)
            ax.set_zlabel('z [m]', fontsize=8)
        return []

    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    fps = 1.0 / (step * dt)
    writer = animation.FFMpegWriter(fps=fps) if path.endswith('.mp4') else animation.PillowWriter(fps=fps)
    anim.save(path, writer=writer, dpi=80)
    plt.close(fig)
    return path
