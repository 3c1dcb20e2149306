"""Robot-agnostic control laws: they receive an rbc.RobotModel, never a file."""
