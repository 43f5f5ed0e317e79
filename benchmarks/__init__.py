"""Benchmarks of crossloco: ``python -m benchmarks all --device cpu|cuda:0 --out benchmarks/out/``.

A plain folder run from the repository root (``python -m benchmarks``), not an installed package.
Modules: :mod:`benchmarks.common` (timing, copy bandwidth, machine info, table/JSON output),
:mod:`benchmarks.kernels` (Warp reward and observation/motion kernels against torch and NumPy),
:mod:`benchmarks.step` (the environment step through :mod:`crossloco.sim.bench`). Results: ``RESULTS.md``.
"""
