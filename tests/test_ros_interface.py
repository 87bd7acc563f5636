"""Message conversions of the ROS adapter: independent of the nodes."""
import math

import numpy as np
from scipy.spatial.transform import Rotation

from mpmpc_common import ros_interface
from mpmpc_common.kinematics import rotation_matrix
from mpmpc_common.ros_interface import (
    CLOCK,
    DIAGNOSTICS,
    SUBSCRIBERS,
    quaternion_msg_from_rpy,
    rpy_from_quaternion_msg,
    stamp_ns,
    step_from_time,
    time_from_step,
)


def test_quaternion_matches_scipy_and_our_rotation_convention():
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in rng.uniform(-1.2, 1.2, size=(100, 3)):
        q = quaternion_msg_from_rpy(roll, pitch, yaw)
        R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        np.testing.assert_allclose(R, rotation_matrix(roll, pitch, yaw), atol=1e-12)
        np.testing.assert_allclose(rpy_from_quaternion_msg(q), (roll, pitch, yaw), atol=1e-12)
        assert math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, rel_tol=1e-12)


def test_sample_stamps_are_exact_nanoseconds():
    for k in (0, 1, 99, 100, 20000, 123456789):
        stamp = time_from_step(k, 0.01)
        assert stamp_ns(stamp) == k * 10_000_000
        assert step_from_time(stamp, 0.01) == k


def test_every_graph_topic_has_its_subscriber_count():
    topics = {v for k, v in vars(ros_interface).items() if k.isupper() and isinstance(v, str) and v.startswith('/')}
    assert set(SUBSCRIBERS) == topics - {CLOCK, DIAGNOSTICS}
