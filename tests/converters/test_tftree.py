import numpy as np
import pytest

from realim.converters.tftree import StaticTree
from realim.errors import ConvertError
from realim.geometry import rot_z, se3
from realim.raw.rosmsgs import RosVersion
from realim.sim.rosout import MessageFactory


def test_static_tree_merges_messages_and_keeps_one_of_two_parents() -> None:
    f = MessageFactory(RosVersion.ROS1)
    A = se3(rot_z(0.3), np.array([1.0, 0.0, 0.5]))
    B = se3(rot_z(-1.0), np.array([0.1, 0.2, 0.0]))
    C = se3(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), np.array([0.0, 0.015, 0.0]))
    tree = StaticTree()
    tree.add_message(f.tf([(0, "base_link", "cam_link", A)]))  # robot_state_publisher
    tree.add_message(
        f.tf(
            [
                (0, "cam_link", "color", B),
                (0, "color", "optical", C),
                (0, "cam_link", "aligned", B),
                (0, "aligned", "optical", C),
            ]
        )
    )
    expected = A @ B @ C
    assert np.allclose(tree.lookup("base_link", "optical"), expected, atol=1e-9)
    assert np.allclose(tree.lookup("optical", "base_link"), np.linalg.inv(expected), atol=1e-9)
    assert np.allclose(tree.lookup("color", "aligned"), np.eye(4), atol=1e-9)
    with pytest.raises(ConvertError, match=r"does not connect 'optical' to 'map'"):
        tree.lookup("map", "optical")
