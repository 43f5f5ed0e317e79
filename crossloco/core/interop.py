"""Warp <-> torch plumbing: which torch device a Warp device is, and launching on torch's stream.

Warp kernels that read or write torch tensors (zero-copy views from ``wp.to_torch``) must run on the
stream torch is using, or the two libraries' work is unordered. On the CPU there are no streams.
"""

from __future__ import annotations

import torch
import warp as wp

from .warp_setup import quiet_warp

quiet_warp()  # before Warp starts (crossloco.core.warp_setup)

__all__ = ["torch_device_of", "torch_stream", "launch_on_torch_stream"]

_streams: dict[tuple[int, int], wp.Stream] = {}  # (device ordinal, torch stream handle) -> Warp wrapper


def torch_device_of(device: wp.context.Device) -> torch.device:
    return torch.device("cuda", device.ordinal) if device.is_cuda else torch.device("cpu")


def torch_stream(device: wp.context.Device) -> wp.Stream:
    """torch's current stream on a CUDA ``device`` as a Warp stream, wrapped once per torch stream."""
    ts = torch.cuda.current_stream(torch_device_of(device))
    key = (device.ordinal, ts.cuda_stream)
    if key not in _streams:
        _streams[key] = wp.stream_from_torch(ts)
    return _streams[key]


def launch_on_torch_stream(kernel, dim, device, inputs, outputs) -> None:
    """``wp.launch`` on ``device``, ordered with torch's work there."""
    if device.is_cuda:
        wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device, stream=torch_stream(device))
    else:
        wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=device)
