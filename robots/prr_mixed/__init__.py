"""A lift–turn–pitch–extend arm: prismatic and revolute joints with non-parallel axes."""
