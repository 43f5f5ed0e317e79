"""One training step (forward, backward, gradient clip, optimiser step) replayed as a CUDA graph.

Why: a PPO or mapper mini-batch step is a few hundred small kernels (two 3 x 512 MLPs forward and backward,
the Gaussian's log-probabilities, the clip, Adam). Launched one by one from Python, the GPU waits on the
host between them; replayed as one graph, it does not (what it saves: benchmarks/RESULTS.md, "CUDA-graph replay of
the update steps").

The same wrapper replays the whole rollout (:meth:`crossloco.learn.runner.Runner.rollout`): the policy's T steps,
each with the env's Warp kernels recorded into the one graph (:meth:`crossloco.sim.env.QuadrupedEnv.step`), so the
host launches a rollout once.

``GraphedStep(fn, enabled)`` wraps ``fn(*inputs) -> tensor`` (or a tuple of tensors):

* disabled (the CPU, several ranks, or ``use_cuda_graph=False`` in the config): every call is ``fn(*inputs)``;
* enabled: the first ``warmup`` calls run ``fn`` eagerly on a side stream (they are real steps; the warm-up
  lets autograd and cuBLAS allocate their workspaces outside the capture), the next call captures ``fn``
  on static copies of its inputs, and from then on every call copies its inputs into those and replays.

What the caller must guarantee, because a replay reads and writes the addresses captured:
``fn`` reads every other tensor (storage, parameters, optimiser state, the learning-rate tensor) in place,
allocated before the capture and never reallocated; the inputs keep their shapes; the optimiser was built
with ``capturable=True``; ``fn`` draws random numbers only from torch's default CUDA generator or from the
``generators`` given (registered with the graph, so each replay draws new numbers, the same ones an eager call would
draw: the mini-batch order is drawn outside, because its steps replay with one order); nothing keeps
``fn``'s autograd graph alive after it returns (its gradient accumulators would carry the stream they were
made on into the capture, which then fails: the PPO step drops its distribution for this). Whoever
replaces tensors ``fn`` reads (``load_state_dict`` of an optimiser) calls :meth:`reset`. The tensor a
replay returns is the graph's own output buffer: consume it before the next call.
If the capture fails, the step raises :class:`GraphCaptureError`, naming the config field that turns graphs off:
falling back to eager is not safe, because a failed capture leaves torch's CUDA random generator in capture
mode (measured: the next ``randperm`` then fails).
"""

from __future__ import annotations

from typing import Callable

import torch

from crossloco.core import distributed


def graphs_usable(requested: bool, device: torch.device | str) -> bool:
    """Whether to capture: asked for, on CUDA, and one process (the ranks' all-reduces stay eager)."""
    return bool(requested) and torch.device(device).type == "cuda" and not distributed.active()


class GraphCaptureError(RuntimeError):
    """A training step could not be captured as a CUDA graph."""


class GraphedStep:
    """``GraphedStep(fn, enabled, warmup=3, name="step", config_key="", generators=())``; call it as ``fn``.
    ``name`` and ``config_key`` (the setting that turns graphs off) go into the error a failed capture raises;
    ``generators``: the torch CUDA generators ``fn`` draws from besides the default one."""

    def __init__(self, fn: Callable[..., torch.Tensor | tuple[torch.Tensor, ...]], enabled: bool, warmup: int = 3,
                 name: str = "step", config_key: str = "", generators: tuple[torch.Generator, ...] = ()):
        self.fn, self.enabled, self.warmup = fn, bool(enabled), int(warmup)
        self.name, self.config_key = name, config_key  # for the error message
        self.generators = tuple(generators)
        # one side stream for the warm-up and the capture: whatever ``fn`` wraps per stream (Warp's view of torch's
        # stream) is made in the warm-up, not while capturing
        self._stream = torch.cuda.Stream() if self.enabled else None
        self.reset()

    def reset(self) -> None:
        """Forget the graph (the tensors it read were replaced): the next calls warm up and capture again."""
        self.graph: torch.cuda.CUDAGraph | None = None
        self._static_inputs: tuple[torch.Tensor, ...] = ()
        self._static_out: torch.Tensor | tuple[torch.Tensor, ...] | None = None
        self._calls = 0

    @property
    def captured(self) -> bool:
        return self.graph is not None

    def __call__(self, *inputs: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, ...]:
        if not self.enabled:
            return self.fn(*inputs)
        if self.graph is None and self._calls < self.warmup:
            self._calls += 1
            side = self._stream
            side.wait_stream(torch.cuda.current_stream())
            with torch.cuda.stream(side):
                out = self.fn(*inputs)
            torch.cuda.current_stream().wait_stream(side)
            return out
        if self.graph is None:
            try:
                self._capture(inputs)
            except Exception as e:  # noqa: BLE001 - whatever broke the capture, say what to do
                self.reset()
                hint = f" (train with --set {self.config_key}=false)" if self.config_key else ""
                raise GraphCaptureError(
                    f"CUDA graph capture of the {self.name} failed{hint}: {type(e).__name__}: {e}") from e
        for static, x in zip(self._static_inputs, inputs):
            static.copy_(x)
        self.graph.replay()
        return self._static_out

    def _capture(self, inputs: tuple[torch.Tensor, ...]) -> None:
        static_inputs = tuple(x.clone() for x in inputs)
        graph = torch.cuda.CUDAGraph()
        for g in self.generators:
            graph.register_generator_state(g)
        self._stream.wait_stream(torch.cuda.current_stream())
        with torch.cuda.graph(graph, stream=self._stream):
            out = self.fn(*static_inputs)
        self.graph, self._static_inputs, self._static_out = graph, static_inputs, out
