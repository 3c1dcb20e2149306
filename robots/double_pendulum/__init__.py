"""A planar double pendulum hanging from a fixed pivot: two revolute joints about y."""
