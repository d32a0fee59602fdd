"""The one `device` setting (`auto | cpu | cuda | cuda:N`) as a torch.device, and the mixed
precision that follows it.

Resolved once per process (the pipeline does it: in-process, in each Ray task, in each Train
worker) and handed to every algorithm, which creates its modules, buffers and masks on it.
"""

from __future__ import annotations

import contextlib

import torch

from mtbrl.errors import ConfigError


def resolve_device(spec: str | torch.device) -> torch.device:
    """`auto`: the first visible CUDA device if torch sees one, else the CPU. `cuda` is the
    current CUDA device, `cuda:N` device N. On CUDA, fp32 matmuls are allowed to run as TF32
    (the tensor cores; the paper's GPUs had none, and a matmul's rounding moves by ~1e-3)."""
    if isinstance(spec, torch.device):
        spec = str(spec)
    if spec == "cpu":
        return torch.device("cpu")
    if spec == "auto":
        if not torch.cuda.is_available():
            return torch.device("cpu")
        spec = "cuda"
    if not spec.startswith("cuda"):
        raise ConfigError(f"device must be auto, cpu, cuda or cuda:N, got {spec!r}")
    if not torch.cuda.is_available():
        raise ConfigError(f"device {spec!r}: torch sees no CUDA device in this process "
                          f"(torch {torch.__version__}); use device auto or cpu")
    index = int(spec.split(":")[1]) if ":" in spec else torch.cuda.current_device()
    if index >= torch.cuda.device_count():
        raise ConfigError(f"device {spec!r}: only {torch.cuda.device_count()} CUDA device(s) "
                          "are visible here")
    torch.backends.cuda.matmul.allow_tf32 = True
    torch.backends.cudnn.allow_tf32 = True
    return torch.device("cuda", index)


def autocast(device: torch.device, precision: str):
    """bf16 autocast on `device` (CPU or CUDA) for precision "bf16"; nothing for "fp32"."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def module_device(module: torch.nn.Module) -> torch.device:
    """Where a module's parameters live."""
    return next(module.parameters()).device
