"""The one `device` setting (`auto | cpu | cuda | cuda:N`) as a torch.device, and the mixed
precision that follows it.

Resolved once per process (the pipeline does it: in-process, in each Ray task, in each Train
worker) and handed to every algorithm, which creates its modules, buffers and masks on it.
"""

from __future__ import annotations

import contextlib
import functools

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


@functools.cache  # the hardware does not change: the step's autocast asks once per device
def native_bf16(device: torch.device) -> bool:
    """Whether `device` multiplies bf16 matrices in hardware: a CUDA device that supports bf16,
    or a CPU with AMX tiles or AVX512-BF16. Elsewhere torch's CPU kernels convert element by
    element: a 12,800 x 512 x 512 bf16 matmul took 5.2 s on an AVX2-only CPU where fp32 took
    80 ms (docs/benchmarks.md, "Contextual BCQ's VAE in bf16")."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def resolve_precision(precision: str, device: torch.device) -> str:
    """A config's precision as run on `device`: "auto" is "bf16" where `native_bf16(device)`,
    else "fp32"; "fp32" and "bf16" are kept as given."""
    if precision == "auto":
        return "bf16" if native_bf16(torch.device(device)) else "fp32"
    if precision not in ("fp32", "bf16"):
        raise ConfigError(f"precision must be fp32, bf16 or auto, got {precision!r}")
    return precision


def autocast(device: torch.device, precision: str):
    """bf16 autocast on `device` (CPU or CUDA) for precision "bf16" (and "auto" where the
    device has native bf16); nothing for "fp32"."""
    if resolve_precision(precision, device) == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def module_device(module: torch.nn.Module) -> torch.device:
    """Where a module's parameters live."""
    return next(module.parameters()).device
