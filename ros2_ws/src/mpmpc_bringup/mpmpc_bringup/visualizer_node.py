"""mpmpc-visualizer: the platform in 3-D for Foxglove or RViz, about 30 Hz, off the 100 Hz chain.

Subscribes to the ship's true pose and the leg states; for every third sample
(scene.DISPLAY_RATE_HZ) that has both, publishes a visualization_msgs/MarkerArray
on /visualization/markers in the world frame: the deck, the lower and upper
platform, the six legs coloured by their tracking error, and the level attitude as
a ghost outline; and the six tracking errors (legs minus the IK of the true ship
attitude) [m] as the positions of a sensor_msgs/JointState on
/visualization/leg_error. Where tf2_msgs is installed (the docker image) it
publishes /tf too; mpmpc-record writes /tf into its recordings either way. The node takes no
part in the lockstep handshake: on or off, the control numbers are the same.
"""
from __future__ import annotations

import sys
from typing import Mapping

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped, TransformStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from mpmpc_common.cdr_codec import read_joint_positions, read_pose_stamped
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.node_runtime import run_node
from mpmpc_common.ros_interface import DATA_QOS, LEG_NAMES, LEG_STATE, SHIP_TRUE_POSE, declare_parameters
from mpmpc_recording.recorder import LEG_ERROR, MARKERS
from mpmpc_recording.scene import WORLD, PlatformScene, StampPairs, roll_pitch, static_transforms

try:
    from tf2_msgs.msg import TFMessage
except ImportError:                 # PyPI has no tf2_msgs; the recorder writes /tf instead
    TFMessage = None

_NS = 1_000_000_000


def _time(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // _NS, nanosec=stamp_ns % _NS)


def marker_array(scene_markers, stamp_ns: int) -> MarkerArray:
    """MarkerSpec list -> visualization_msgs/MarkerArray stamped ``stamp_ns``, frame world."""
    out = MarkerArray()
    for spec in scene_markers:
        marker = Marker()
        marker.header.stamp, marker.header.frame_id = _time(stamp_ns), WORLD
        marker.ns, marker.id, marker.type, marker.action = spec.ns, spec.id, spec.type, Marker.ADD
        marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = (float(v) for v in spec.pose[:3])
        marker.pose.orientation.x, marker.pose.orientation.y, marker.pose.orientation.z, marker.pose.orientation.w = (
            float(v) for v in spec.pose[3:])
        marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in spec.scale)
        marker.color = ColorRGBA(r=spec.rgba[0], g=spec.rgba[1], b=spec.rgba[2], a=spec.rgba[3])
        marker.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in spec.points]
        marker.colors = [ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a)) for r, g, b, a in spec.colors]
        marker.frame_locked = False
        out.markers.append(marker)
    return out


class VisualizerNode(Node):
    """Markers (and /tf where tf2_msgs exists) of the displayed samples.

    Parameters
    ----------
    params : mapping, optional
        Validated parameters (the launcher passes its own); without, the node declares them.
    """

    logs_start_and_stop = True          # its own lines: its rate is not the sample rate

    def __init__(self, params: Mapping | None = None, **kwargs):
        super().__init__('visualizer', **kwargs)
        params = declare_parameters(self) if params is None else params
        self.dt = params['timing.sample_time_s']
        self.scene = PlatformScene(PlatformGeometry.from_params(params), params['ship.rotation_centre_depth_m'])
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS, DATA_QOS)
        self.error_pub = self.create_publisher(JointState, LEG_ERROR, DATA_QOS)
        self.tf_pub = self.create_publisher(TFMessage, '/tf', 100) if TFMessage is not None else None
        self.create_subscription(PoseStamped, SHIP_TRUE_POSE, self.on_ship_pose, DATA_QOS, raw=True)
        self.create_subscription(JointState, LEG_STATE, self.on_legs, DATA_QOS, raw=True)
        self.pairs = StampPairs('attitude', 'legs', self.dt)     # a sample's leg state may come first
        self.published = 0
        self.get_logger().info(f'publishes {MARKERS} (MarkerArray) at about '
                               f'{1.0 / (self.dt * round(1.0 / (30.0 * self.dt))):.0f} Hz'
                               + (' and /tf' if self.tf_pub else '') + ' from the true ship pose and the legs')

    def on_ship_pose(self, data: bytes) -> None:
        try:
            stamp, _, pose = read_pose_stamped(data)
        except ValueError:
            return
        self.draw(stamp, self.pairs.add('attitude', stamp, roll_pitch(pose[3:])))

    def on_legs(self, data: bytes) -> None:
        try:
            stamp, _, _, legs = read_joint_positions(data)
        except ValueError:
            return
        if len(legs) == 6 and np.isfinite(legs).all():
            self.draw(stamp, self.pairs.add('legs', stamp, np.asarray(legs)))

    def draw(self, stamp: int, sample) -> None:
        if sample is None:
            return
        stamp = self.pairs.sample_stamp(stamp)          # real time: the ship's stamp, not the plant tick's
        attitude, legs = sample
        try:
            markers = self.scene.markers(*attitude, legs)
        except ValueError:                               # no assembly for these legs: nothing to draw
            return
        self.marker_pub.publish(marker_array(markers, stamp))
        errors = self.scene.tracking_error(*attitude, legs)
        error = JointState(name=list(LEG_NAMES), position=[float(e) for e in errors])
        error.header.stamp, error.header.frame_id = _time(stamp), WORLD
        self.error_pub.publish(error)
        if self.tf_pub is not None:
            self.tf_pub.publish(self.tf_message(stamp, attitude, legs))
        self.published += 1

    def tf_message(self, stamp: int, attitude, legs) -> 'TFMessage':
        msg = TFMessage()
        for t in self.scene.transforms(*attitude, legs) + static_transforms(self.scene.depth_m):
            ts = TransformStamped()
            ts.header.stamp, ts.header.frame_id, ts.child_frame_id = _time(stamp), t.parent, t.child
            ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = (
                float(v) for v in t.translation)
            r = ts.transform.rotation
            r.x, r.y, r.z, r.w = (float(v) for v in t.rotation)
            msg.transforms.append(ts)
        return msg

    def destroy_node(self) -> None:
        self.get_logger().info(f'stopped after {self.published} marker arrays')
        super().destroy_node()


def main(argv=None) -> int:
    return run_node(VisualizerNode, argv)


if __name__ == '__main__':
    sys.exit(main())
