"""Input standardisation: (x - mean) / std with the statistics of the training data, kept as
buffers so a checkpoint or a policy copy carries them."""

from __future__ import annotations

import copy

import torch
from torch import nn

MIN_STD = 1e-3  # a dimension whose data never moves (std below this) is only shifted


class Standardiser(nn.Module):
    """`x -> (x - mean) / std` per last dimension; the identity until `fit` (or a state_dict)
    gives it statistics."""

    def __init__(self, dim: int, device: torch.device | str | None = None):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, device=device))
        self.register_buffer("std", torch.ones(dim, device=device))

    def fit(self, mean: torch.Tensor, std: torch.Tensor) -> "Standardiser":
        if mean.shape != self.mean.shape or std.shape != self.std.shape:
            raise ValueError(f"statistics of shape {tuple(self.mean.shape)} expected, got "
                             f"{tuple(mean.shape)} and {tuple(std.shape)}")
        self.mean.copy_(mean)
        self.std.copy_(torch.where(std > MIN_STD, std, torch.ones_like(std)))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


def standardiser(dim: int, enabled: bool, device: torch.device | str | None = None) -> nn.Module:
    """A `Standardiser`, or the stateless identity when not `enabled` (state_dicts unchanged)."""
    return Standardiser(dim, device) if enabled else nn.Identity()


def identity_where_missing(module: nn.Module, *names: str) -> None:
    """For `__setstate__`: a module pickled before it had the input standardisers `names` gets
    the identity for each (what it computed then), so old policy files still load."""
    for name in names:
        if name not in module._modules:
            module._modules[name] = nn.Identity()


def fit_if_standardiser(module: nn.Module, mean: torch.Tensor, std: torch.Tensor) -> None:
    """`module.fit(mean, std)` where `module` is a Standardiser; nothing for the identity."""
    if isinstance(module, Standardiser):
        module.fit(mean.to(module.mean.device), std.to(module.std.device))


def fold_into_first_layer(mlp: nn.Module, inputs: nn.Module) -> nn.Module:
    """A copy of `mlp` that reads raw inputs where `mlp` reads its first `dim` inputs through
    the Standardiser `inputs`: W (x - m) / s + b = (W / s) x + (b - W m / s), exactly. The
    identity gives a plain copy. (Transfer's SAC critics start from Q_D and read raw states.)"""
    out = copy.deepcopy(mlp)
    if isinstance(inputs, Standardiser):
        first = out.layers[0]
        dim = inputs.mean.shape[0]
        with torch.no_grad():
            w = first.weight[:, :dim] / inputs.std
            first.bias -= w @ inputs.mean
            first.weight[:, :dim] = w
    return out
