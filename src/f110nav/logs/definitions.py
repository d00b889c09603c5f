"""Message definitions of the interfaces f110nav logs, read from the packaged `interfaces/`.

rosbags parses them into its type store, so bags are written and read with no ROS install.
"""

from __future__ import annotations

from importlib import resources

_FILES = {
    "amrl_msgs/msg/AckermannCurvatureDriveMsg": "amrl_msgs/msg/AckermannCurvatureDriveMsg.msg",
    "ackermann_msgs/msg/AckermannDrive": "ackermann_msgs/msg/AckermannDrive.msg",
    "ackermann_msgs/msg/AckermannDriveStamped": "ackermann_msgs/msg/AckermannDriveStamped.msg",
    "f110nav_msgs/msg/DriveGoal": "f110nav_msgs/msg/DriveGoal.msg",
    "f110nav_msgs/msg/NavStatus": "f110nav_msgs/msg/NavStatus.msg",
}


def custom_msg_definitions() -> dict[str, str]:
    """{type name: .msg text} for the non-standard interfaces f110nav uses."""
    root = resources.files("f110nav") / "interfaces"
    return {name: (root / path).read_text(encoding="utf-8") for name, path in _FILES.items()}
