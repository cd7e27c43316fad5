"""Gait libraries in other trainers' trajectory formats (``robot_rl``: the CLF-RL authors' YAML Bézier files)."""
