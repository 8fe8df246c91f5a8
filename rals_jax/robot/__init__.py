"""The robot: arm kinematics and reach, the controller, the catch-point rules."""
