"""Views of robots and their runs (Meshcat)."""
