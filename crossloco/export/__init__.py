"""What a user takes away from a trained policy: recorded rollouts, USD stages, videos and previews, the HTML
player (``player/``), the ONNX / TorchScript policy and its run in C MuJoCo (sim-to-sim).
"""
