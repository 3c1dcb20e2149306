"""A spatial 6-revolute-joint arm with UR5-like kinematics and masses."""
