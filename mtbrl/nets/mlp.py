"""Plain multi-layer perceptrons: the building block of every network in the paper."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


class MLP(nn.Module):
    """`in_dim -> hidden[0] -> ... -> hidden[-1] -> out_dim` with ReLU between layers.

    The paper writes its networks as "MLP with n hidden layers of w nodes, ReLU" (Tables 2-4);
    `MLP(d, [w] * n, out)` is exactly that. Inputs are concatenated when several are given.
    `init`: "torch" (nn.Linear's default) or "rlkit" (the official code's, see `rlkit_init_`).
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, init: str = "torch",
                 device: torch.device | str | None = None):
        super().__init__()
        dims = [in_dim, *hidden, out_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b, device=device) for a, b in zip(dims[:-1], dims[1:]))
        apply_init(self.layers, init)

    @property
    def in_dim(self) -> int:
        return self.layers[0].in_features

    @property
    def out_dim(self) -> int:
        return self.layers[-1].out_features

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        x = inputs[0] if len(inputs) == 1 else torch.cat(inputs, dim=-1)
        for layer in self.layers[:-1]:
            x = layer(x).relu_()  # in place: an affine map's backward does not need its output
        return self.layers[-1](x)


INITS = ("torch", "rlkit")
RLKIT_LAST_LAYER = 3e-3  # rlkit Mlp's init_w
RLKIT_HIDDEN_BIAS = 0.1  # rlkit Mlp's b_init_value


def rlkit_init_(layers: Sequence[nn.Module]) -> None:
    """The official rlkit Mlp's initialisation, in place (SPEC.md, "Fidelity"): hidden weights
    U(-1/sqrt(f), 1/sqrt(f)) with f = size(0) of torch's (out, in) weight, i.e. the layer's OUTPUT
    width (rlkit's `fanin_init` reads size(0); kept as the official runs had it), hidden biases 0.1,
    the last layer's weights and biases U(-3e-3, 3e-3). Works on nn.Linear and on EnsembleLinear
    (weight (E, in, out): every member drawn the same way)."""
    with torch.no_grad():
        for layer in layers[:-1]:
            out_width = layer.weight.shape[0] if isinstance(layer, nn.Linear) else layer.weight.shape[-1]
            bound = 1.0 / math.sqrt(out_width)
            layer.weight.uniform_(-bound, bound)
            layer.bias.fill_(RLKIT_HIDDEN_BIAS)
        layers[-1].weight.uniform_(-RLKIT_LAST_LAYER, RLKIT_LAST_LAYER)
        layers[-1].bias.uniform_(-RLKIT_LAST_LAYER, RLKIT_LAST_LAYER)


def apply_init(layers: Sequence[nn.Module], init: str) -> None:
    """`init` "torch": leave the layers' default initialisation; "rlkit": `rlkit_init_`."""
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    if init == "rlkit":
        rlkit_init_(layers)


def soft_update(target: nn.Module, online: nn.Module, rate: float) -> None:
    """target <- (1 - rate) * target + rate * online, in place (Polyak averaging)."""
    with torch.no_grad():
        for t, o in zip(target.parameters(), online.parameters()):
            t.lerp_(o, rate)


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel (one pass over all parameters; 4.7x faster than the default
    on 24M parameters here), falling back to the default where it is unsupported."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr)
