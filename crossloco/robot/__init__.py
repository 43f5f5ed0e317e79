"""The robot: descriptions as data (``descriptions/*.toml``), its URDF merged into a rigid-body tree, its USD and
MJCF models, the env's robot with the config's overrides, and the engineered retargeting of human clips onto its
legs (the DeepMimic baseline's reference; it reads human clips, so this layer may import :mod:`crossloco.motion`).
"""
