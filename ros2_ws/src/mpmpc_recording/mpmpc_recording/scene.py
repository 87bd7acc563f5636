"""What a 3-D view of the platform shows, as plain numbers: frames and markers (no rclpy).

Frames (REP-103, z up): ``world`` is the inertial frame {g} (origin at the base centre at
rest); ``ship`` sits at the ship's rotation centre, depth d below the base, and turns with
the ship; ``base_link`` is the lower platform {e}, fixed on the ship d above ``ship``
(static); ``platform`` is the upper platform {p}. Markers are in ``world``: the deck
(moving with the true ship motion), the lower and upper platform plates, the six legs
coloured by their tracking error (green 0, yellow half, red at ``error_full_scale_m`` or
more), and the level attitude as a ghost outline of the upper platform at its home pose.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import base_pose_in_inertial, residual_motion, rotation_matrix, stabilizing_leg_lengths
from mpmpc_common.quaternion import rpy_from_quaternion

WORLD, SHIP, BASE, PLATFORM = 'world', 'ship', 'base_link', 'platform'
# Marker types of visualization_msgs/Marker.
ARROW, CUBE, LINE_STRIP, LINE_LIST, TRIANGLE_LIST = 0, 1, 4, 5, 11
DECK_SIZE_M = (2.4, 1.8, 0.04)
DISPLAY_RATE_HZ = 30.0
LEG_WIDTH_M = 0.03


@dataclass(frozen=True)
class Transform:
    """``child`` in ``parent``: translation [m] and quaternion (x, y, z, w)."""

    parent: str
    child: str
    translation: np.ndarray
    rotation: np.ndarray


@dataclass(frozen=True)
class MarkerSpec:
    """One visualization_msgs/Marker in ``world``: pose (x, y, z, qx, qy, qz, qw), scale, colour, points."""

    ns: str
    id: int
    type: int
    pose: np.ndarray
    scale: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    points: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    colors: np.ndarray = field(default_factory=lambda: np.empty((0, 4)))


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (x, y, z, w), w >= 0."""
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = np.copysign(np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    return np.array([x, y, z, w])


def error_colour(error_m: np.ndarray, full_scale_m: float) -> np.ndarray:
    """(n,) tracking errors -> (n, 4) RGBA: green at 0, yellow at half scale, red at full scale or more."""
    f = np.clip(np.abs(error_m) / full_scale_m, 0.0, 1.0)
    return np.stack([np.minimum(1.0, 2.0 * f), np.minimum(1.0, 2.0 * (1.0 - f)), np.zeros_like(f),
                     np.ones_like(f)], axis=-1)


def _pose(position: np.ndarray, R: np.ndarray) -> np.ndarray:
    return np.concatenate([position, quaternion_from_matrix(R)])


def _plate(joints: np.ndarray) -> np.ndarray:
    """(6, 3) joints in order around the plate -> (12, 3) TRIANGLE_LIST points (fan about the centre)."""
    centre = joints.mean(axis=0)
    return np.concatenate([[centre, joints[i], joints[(i + 1) % 6]] for i in range(6)])


def _outline(joints: np.ndarray) -> np.ndarray:
    return np.concatenate([joints, joints[:1]])


class PlatformScene:
    """Frames and markers of one sample from the ship's true attitude and the six leg lengths.

    Parameters
    ----------
    geometry : PlatformGeometry
    rotation_centre_depth_m : float
        Depth d of the ship's rotation centre below the base [m].
    error_full_scale_m : float
        Tracking error drawn fully red [m].
    """

    def __init__(self, geometry: PlatformGeometry, rotation_centre_depth_m: float, error_full_scale_m: float = 0.005):
        self.geometry = geometry
        self.depth_m = float(rotation_centre_depth_m)
        self.full_scale_m = float(error_full_scale_m)
        # Joints in order around each plate (the legs' numbering crosses between pairs).
        self._base_order = np.argsort(np.arctan2(geometry.base_joints[:, 1], geometry.base_joints[:, 0]) % (2 * np.pi))
        self._top_order = np.argsort(np.arctan2(geometry.top_joints[:, 1], geometry.top_joints[:, 0]) % (2 * np.pi))
        self._residual = np.zeros(6)            # warm start of the forward kinematics

    def platform_pose(self, roll: float, pitch: float, legs_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Origin (3,) and attitude (3, 3) of {p} in {g} for the legs on the ship at (roll, pitch) [rad]."""
        self._residual = residual_motion(self.geometry, np.asarray(legs_m, dtype=float), roll, pitch, self.depth_m,
                                         self._residual)
        q = self._residual
        return q[:3] + (0.0, 0.0, self.geometry.home_height_m), rotation_matrix(q[3], q[4], q[5])

    def joints(self, roll: float, pitch: float, legs_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(6, 3) base joints and (6, 3) top joints of legs 1..6 in {g} [m]."""
        g_e, g_r_e = base_pose_in_inertial(roll, pitch, self.depth_m)
        g_p, g_r_p = self.platform_pose(roll, pitch, legs_m)
        return g_e + self.geometry.base_joints @ g_r_e.T, g_p + self.geometry.top_joints @ g_r_p.T

    def transforms(self, roll: float, pitch: float, legs_m: np.ndarray) -> list[Transform]:
        """world -> ship and base_link -> platform of one sample (ship -> base_link: :func:`static_transforms`)."""
        g_e, g_r_e = base_pose_in_inertial(roll, pitch, self.depth_m)
        g_p, g_r_p = self.platform_pose(roll, pitch, legs_m)
        return frame_transforms(g_e, g_r_e, g_p, g_r_p, self.depth_m)

    def tracking_error(self, roll: float, pitch: float, legs_m: np.ndarray) -> np.ndarray:
        """(6,) legs minus the legs that hold the platform level for the true attitude [m]."""
        return np.asarray(legs_m, dtype=float) - stabilizing_leg_lengths(self.geometry, roll, pitch, self.depth_m)

    def markers(self, roll: float, pitch: float, legs_m: np.ndarray) -> list[MarkerSpec]:
        """The markers of one sample (module doc), all in ``world``."""
        legs_m = np.asarray(legs_m, dtype=float)
        g_e, g_r_e = base_pose_in_inertial(roll, pitch, self.depth_m)
        base, top = self.joints(roll, pitch, legs_m)
        identity = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        colours = np.repeat(error_colour(self.tracking_error(roll, pitch, legs_m), self.full_scale_m), 2, axis=0)
        deck_centre = g_e + g_r_e @ np.array([0.0, 0.0, -DECK_SIZE_M[2] / 2 - 0.01])
        level = self.geometry.top_joints + (0.0, 0.0, self.geometry.home_height_m)
        return [
            MarkerSpec('deck', 0, CUBE, _pose(deck_centre, g_r_e), DECK_SIZE_M, (0.45, 0.5, 0.58, 1.0)),
            MarkerSpec('lower_platform', 0, TRIANGLE_LIST, identity, (1.0, 1.0, 1.0), (0.25, 0.25, 0.3, 1.0),
                       _plate(base[self._base_order])),
            MarkerSpec('upper_platform', 0, TRIANGLE_LIST, identity, (1.0, 1.0, 1.0), (0.75, 0.75, 0.8, 1.0),
                       _plate(top[self._top_order])),
            MarkerSpec('legs', 0, LINE_LIST, identity, (LEG_WIDTH_M, 0.0, 0.0), (1.0, 1.0, 1.0, 1.0),
                       np.stack([base, top], axis=1).reshape(12, 3), colours),
            MarkerSpec('level_attitude', 0, LINE_STRIP, identity, (0.01, 0.0, 0.0), (0.1, 0.8, 0.2, 0.6),
                       _outline(level[self._top_order])),
        ]


def frame_transforms(g_e: np.ndarray, g_r_e: np.ndarray, g_p: np.ndarray, g_r_p: np.ndarray,
                     depth_m: float) -> list[Transform]:
    """world -> ship and base_link -> platform from the poses of {e} and {p} in {g} (origins (3,), (3, 3))."""
    centre = np.array([0.0, 0.0, -depth_m])          # the rotation centre is fixed in {g}
    return [Transform(WORLD, SHIP, centre, quaternion_from_matrix(g_r_e)),
            Transform(BASE, PLATFORM, g_r_e.T @ (g_p - g_e), quaternion_from_matrix(g_r_e.T @ g_r_p))]


def static_transforms(depth_m: float) -> list[Transform]:
    """ship -> base_link: the base centre d above the rotation centre."""
    return [Transform(SHIP, BASE, np.array([0.0, 0.0, depth_m]), np.array([0.0, 0.0, 0.0, 1.0]))]


def on_display_grid(stamp_ns: int, sample_time_s: float, rate_hz: float = DISPLAY_RATE_HZ) -> bool:
    """Whether the sample of ``stamp_ns`` is one of those drawn (every round(1 / (rate dt)) th sample)."""
    every = max(1, round(1.0 / (rate_hz * sample_time_s)))
    return round(stamp_ns * 1e-9 / sample_time_s) % every == 0


def matrix_from_quaternion(q) -> np.ndarray:
    """(x, y, z, w) -> (3, 3) rotation."""
    x, y, z, w = (float(v) for v in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def sample_stamp(stamp_ns: int, sample_time_ns: int) -> int:
    """The stamp of the sample a message stamped ``stamp_ns`` belongs to: the first grid point (a whole
    number of sample periods) at or after it.

    The ship stamps its samples on the grid; in real time the plant stamps the leg state and the platform
    pose of the tick that brings the legs to sample k at the tick's time, ``plant.tick_lead_s`` before k's
    grid point (lockstep: at k's own stamp), as the report files them (:mod:`mpmpc_recording.recording`).
    """
    return -(-int(stamp_ns) // sample_time_ns) * sample_time_ns


class StampPairs:
    """Pairs the messages of two streams by sample (:func:`sample_stamp`), whichever comes first; off the
    display grid dropped.

    At most ``limit`` unpaired values are kept per stream (a partner that never comes).
    """

    def __init__(self, first: str, second: str, sample_time_s: float, limit: int = 100):
        self.names = (first, second)
        self.sample_time_s = sample_time_s
        self.sample_ns = int(round(sample_time_s * 1e9))
        self.limit = limit
        self.pending: dict[str, dict[int, object]] = {first: {}, second: {}}

    def sample_stamp(self, stamp_ns: int) -> int:
        """The stamp of the sample of a message stamped ``stamp_ns`` (:func:`sample_stamp`)."""
        return sample_stamp(stamp_ns, self.sample_ns)

    def add(self, which: str, stamp_ns: int, value) -> tuple | None:
        """The (first, second) values of the sample of ``stamp_ns`` once both are in, else None."""
        stamp_ns = self.sample_stamp(stamp_ns)
        if not on_display_grid(stamp_ns, self.sample_time_s):
            return None
        first, second = self.names
        partner = self.pending[second if which == first else first].pop(stamp_ns, None)
        if partner is None:
            mine = self.pending[which]
            mine[stamp_ns] = value
            if len(mine) > self.limit:
                del mine[min(mine)]
            return None
        return (value, partner) if which == first else (partner, value)


class PoseFrames:
    """The recorder's ``/tf``: the ship's and the platform's poses (x, y, z, qx, qy, qz, qw) in {g} of a
    displayed sample, paired into its transforms."""

    def __init__(self, depth_m: float, sample_time_s: float):
        self.depth_m = depth_m
        self.pairs = StampPairs(SHIP, PLATFORM, sample_time_s)

    def sample_stamp(self, stamp_ns: int) -> int:
        """The stamp of the sample (a ship stamp) a pose stamped ``stamp_ns`` belongs to."""
        return self.pairs.sample_stamp(stamp_ns)

    def add(self, which: str, stamp_ns: int, pose) -> list[Transform] | None:
        """``which`` is SHIP or PLATFORM; returns the sample's transforms once both poses are in."""
        both = self.pairs.add(which, stamp_ns, pose)
        if both is None:
            return None
        ship, platform = both
        return frame_transforms(np.asarray(ship[:3]), matrix_from_quaternion(ship[3:]), np.asarray(platform[:3]),
                                matrix_from_quaternion(platform[3:]), self.depth_m)


def roll_pitch(quaternion_xyzw) -> tuple[float, float]:
    """Roll and pitch [rad] of a pose's quaternion (x, y, z, w)."""
    roll, pitch, _ = rpy_from_quaternion(*quaternion_xyzw)
    return float(roll), float(pitch)
