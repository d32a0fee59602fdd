"""Batched ensembles: E members' weights in one tensor, one `baddbmm` per layer.

A Python loop over E small `nn.Module`s spends most of its time in dispatch; stacking the
members turns E small matmuls into one batched matmul (bench/bench_teachers.py measures it).
The same layer stacks the K BCQ teachers for the distillation step (one call for all tasks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from mtbrl.nets.mlp import MLP, apply_init


class EnsembleLinear(nn.Module):
    """E independent affine maps: x (E, B, in) -> (E, B, out) = x @ W_e + b_e."""

    def __init__(self, members: int, in_dim: int, out_dim: int,
                 device: torch.device | str | None = None):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_dim, out_dim, device=device))
        self.bias = nn.Parameter(torch.empty(members, 1, out_dim, device=device))
        bound = 1.0 / math.sqrt(in_dim)  # nn.Linear's default initialisation, per member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleMLP(nn.Module):
    """E MLPs of identical shape evaluated together; input (E, B, in) or (B, in) (shared).
    `init` as MLP's ("torch" or "rlkit")."""

    def __init__(self, members: int, in_dim: int, hidden: Sequence[int], out_dim: int,
                 init: str = "torch", device: torch.device | str | None = None):
        super().__init__()
        dims = [in_dim, *hidden, out_dim]
        self.members = members
        self.layers = nn.ModuleList(
            EnsembleLinear(members, a, b, device) for a, b in zip(dims[:-1], dims[1:])
        )
        apply_init(self.layers, init)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """Inputs (E, B, d) per member or (B, d) shared; several are concatenated."""
        if len(inputs) > 1 and any(t.dim() == 3 for t in inputs):
            inputs = tuple(t.unsqueeze(0).expand(self.members, -1, -1) if t.dim() == 2 else t
                           for t in inputs)
        x = inputs[0] if len(inputs) == 1 else torch.cat(inputs, dim=-1)
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.members, -1, -1)
        for layer in self.layers[:-1]:
            x = layer(x).relu_()  # in place: an affine map's backward does not need its output
        return self.layers[-1](x)

    @classmethod
    def stack(cls, mlps: Sequence[MLP]) -> "EnsembleMLP":
        """One batched module holding copies of the weights of identically shaped MLPs (on the
        first one's device)."""
        first = mlps[0]
        hidden = [layer.out_features for layer in first.layers[:-1]]
        ens = cls(len(mlps), first.in_dim, hidden, first.out_dim,
                  device=first.layers[0].weight.device)
        with torch.no_grad():
            for li, layer in enumerate(ens.layers):
                layer.weight.copy_(torch.stack([m.layers[li].weight.t() for m in mlps]))
                layer.bias.copy_(torch.stack([m.layers[li].bias[None] for m in mlps]))
        return ens

    def member(self, index: int) -> MLP:
        """Member `index` as a standalone MLP with a copy of its weights."""
        hidden = [layer.weight.shape[2] for layer in self.layers[:-1]]
        mlp = MLP(self.layers[0].weight.shape[1], hidden, self.layers[-1].weight.shape[2],
                  device=self.layers[0].weight.device)
        with torch.no_grad():
            for src, dst in zip(self.layers, mlp.layers):
                dst.weight.copy_(src.weight[index].t())
                dst.bias.copy_(src.bias[index, 0])
        return mlp


def concat_ensembles(ensembles: Sequence[EnsembleMLP]) -> EnsembleMLP:
    """One EnsembleMLP whose members are all members of `ensembles`, in order."""
    first = ensembles[0]
    hidden = [layer.weight.shape[2] for layer in first.layers[:-1]]
    members = sum(e.members for e in ensembles)
    out = EnsembleMLP(members, first.layers[0].weight.shape[1], hidden, first.layers[-1].weight.shape[2],
                      device=first.layers[0].weight.device)
    with torch.no_grad():
        for li, layer in enumerate(out.layers):
            layer.weight.copy_(torch.cat([e.layers[li].weight for e in ensembles]))
            layer.bias.copy_(torch.cat([e.layers[li].bias for e in ensembles]))
    return out
