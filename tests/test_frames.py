import numpy as np
import pytest

from pedibench.core.errors import UnknownNameError
from pedibench.core.frames import ControlFrame, Frame, express, world_to_base, yaw_rotation
from pedibench.core.state import RobotState, quat_to_rotation


def _state(pos, yaw, pitch=0.0):
    q_yaw = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    q_pitch = np.array([np.cos(pitch / 2), 0, np.sin(pitch / 2), 0])
    w1, x1, y1, z1 = q_yaw
    w2, x2, y2, z2 = q_pitch
    quat = np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )
    z = np.zeros(12)
    return RobotState(
        0.0, np.array(pos, float), quat, np.zeros(3), np.zeros(3), z, z, z, np.zeros((4, 3)), np.ones(4, bool)
    )


def test_quaternion_rotation_matches_yaw():
    np.testing.assert_allclose(quat_to_rotation(_state([0, 0, 0], 0.7).base_quat_wxyz), yaw_rotation(0.7), atol=1e-12)


def test_control_frame_locks_position_and_heading():
    s = _state([1.0, 2.0, 0.5], np.pi / 2, pitch=0.1)
    cf = ControlFrame.lock(s)
    assert cf.yaw_rad == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(cf.to_world(np.array([1.0, 0, 0])), [1.0, 3.0, 0.5], atol=1e-12)  # x = heading
    p = np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(cf.from_world(cf.to_world(p)), p, atol=1e-12)


def test_base_frame_moves_with_the_base():
    s0, s1 = _state([0, 0, 0.5], 0.0), _state([0.5, 0, 0.5], 0.3)
    cf = ControlFrame.lock(s0)
    target_world = cf.to_world(np.array([0.6, -0.25, -0.25]))
    np.testing.assert_allclose(express(target_world, Frame.CONTROL, s1, cf), [0.6, -0.25, -0.25], atol=1e-12)
    in_base = express(target_world, Frame.BASE, s1, cf)
    np.testing.assert_allclose(s1.rotation_base_to_world @ in_base + s1.base_pos_world, target_world, atol=1e-12)
    np.testing.assert_allclose(world_to_base(s1.base_pos_world, s1), 0, atol=1e-12)


def test_unknown_frame():
    with pytest.raises(UnknownNameError, match="valid frames: base, control, world"):
        Frame.parse("map")
