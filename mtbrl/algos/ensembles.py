"""Reward and next-state prediction ensembles (Alg. 2, Table 3) and relabelling by them (Alg. 3).

Each member is an MLP (s, a) -> target in one batched module (nets/ensemble.py); members differ
by initialisation and by their own mini-batches. Inputs and targets are standardised with the
batch's statistics; `mean_std` answers in the original units.
"""

from __future__ import annotations

import torch
from torch import nn

from mtbrl.config import EnsembleConfig
from mtbrl.data import TaskBatch, Transitions
from mtbrl.nets import EnsembleMLP, adam


class Normaliser(nn.Module):
    """x -> (x - mean) / std with statistics fixed from data (std floored at 1e-6)."""

    def __init__(self, dim: int, device: torch.device | str | None = None):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, device=device))
        self.register_buffer("std", torch.ones(dim, device=device))

    def fit(self, x: torch.Tensor) -> None:
        x = x.to(self.mean.device)
        self.mean.copy_(x.mean(0))
        self.std.copy_(x.std(0).clamp_min(1e-6))


class PredictionEnsemble(nn.Module):
    """E regressors of `target` ("reward": r, "next_state": s' predicted as s + delta)."""

    def __init__(self, obs_dim: int, act_dim: int, target: str, cfg: EnsembleConfig,
                 device: torch.device | str = "cpu"):
        super().__init__()
        if target not in ("reward", "next_state"):
            raise ValueError(f"target must be 'reward' or 'next_state', got {target!r}")
        self.target, self.cfg = target, cfg
        out_dim = 1 if target == "reward" else obs_dim
        self.net = EnsembleMLP(cfg.members, obs_dim + act_dim, cfg.hidden, out_dim, cfg.init,
                               device=device)
        self.x_norm = Normaliser(obs_dim + act_dim, device)
        self.y_norm = Normaliser(out_dim, device)
        self.register_buffer("steps", torch.zeros((), dtype=torch.long, device=device))

    @property
    def device(self) -> torch.device:
        return self.x_norm.mean.device

    def fit_normalisers(self, batch: TaskBatch) -> None:
        self.x_norm.fit(torch.cat([batch.obs, batch.action], dim=-1))
        self.y_norm.fit(self._raw_target(batch.obs, batch.reward, batch.next_obs))

    def _raw_target(self, obs, reward, next_obs) -> torch.Tensor:
        return reward if self.target == "reward" else next_obs - obs

    def predict(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Every member's prediction in original units: (E, *batch, out_dim)."""
        x = (torch.cat([obs, action], dim=-1) - self.x_norm.mean) / self.x_norm.std
        shape = x.shape[:-1]
        y = self.net(x.reshape(-1, x.shape[-1])) * self.y_norm.std + self.y_norm.mean
        y = y.reshape(self.cfg.members, *shape, -1)
        return y if self.target == "reward" else obs.unsqueeze(0) + y

    @torch.no_grad()
    def mean_std(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and std over members (Alg. 3 lines 3-4): the unbiased std (torch.std's default, E - 1
        in the denominator), as the official code computed it. With one member the std is 0."""
        y = self.predict(obs, action)
        std = y.std(0) if self.cfg.members > 1 else torch.zeros_like(y[0])
        return y.mean(0), std

    def loss(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor,
             next_obs: torch.Tensor) -> torch.Tensor:
        """Mean over members of each member's MSE on its own mini-batch: inputs (E, B, .)."""
        x = (torch.cat([obs, action], dim=-1) - self.x_norm.mean) / self.x_norm.std
        y = (self._raw_target(obs, reward, next_obs) - self.y_norm.mean) / self.y_norm.std
        return (self.net(x) - y).square().mean()


class EnsembleTrainer:
    """Alg. 2 for all members at once: Adam on the batched module, one mini-batch per member.
    The task batch is copied to the model's device once; indices are drawn on the CPU."""

    def __init__(self, model: PredictionEnsemble, batch: TaskBatch):
        self.model, self.batch = model, batch
        self.data = Transitions(batch.obs, batch.action, batch.reward, batch.next_obs,
                                batch.terminal).to(model.device)
        self.opt = adam(model.net.parameters(), model.cfg.lr)
        if int(model.steps) == 0:
            model.fit_normalisers(batch)

    @property
    def steps(self) -> int:
        return int(self.model.steps)

    def update(self, generator: torch.Generator | None = None) -> dict[str, float]:
        cfg = self.model.cfg
        index = torch.randint(len(self.batch), (cfg.members, cfg.batch_size), generator=generator,
                              device="cpu" if generator is None else generator.device)
        b = Transitions(*(t[index.to(self.model.device)] for t in self.data))
        loss = self.model.loss(b.obs, b.action, b.reward, b.next_obs)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.model.steps += 1
        return {"loss": loss.item()}

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])


class Relabeller(nn.Module):
    """Alg. 3 for many tasks at once: K_i ensembles relabel every context transition of K_j tasks.

    Holds the K_i reward ensembles (and next-state ensembles where dynamics differ) stacked in
    one batched module of K_i * E members, so relabelling a whole step is one bmm per layer.
    """

    def __init__(self, rewards: list[PredictionEnsemble],
                 next_states: list[PredictionEnsemble] | None = None):
        super().__init__()
        self.k = len(rewards)
        self.members = rewards[0].cfg.members
        self.reward = _Stacked(rewards)
        self.next_state = _Stacked(next_states) if next_states else None

    @torch.no_grad()
    def forward(self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor,
                reward_threshold: float, next_state_threshold: float | None = None):
        """obs (M, d) -> relabelled reward (K_i, M, 1), next state (K_i, M, d), accepted (K_i, M).

        Accepted where the reward ensemble's std < reward_threshold (Alg. 3 line 3) and, with
        a next-state ensemble, the mean over dimensions of its std < next_state_threshold.
        A one-member ensemble has no std and accepts everything (appendix I.2).
        """
        mean, std = self.reward(obs, action)
        accepted = std[..., 0] < reward_threshold
        new_next = next_obs.expand(self.k, *next_obs.shape)
        if self.next_state is not None:
            ns_mean, ns_std = self.next_state(obs, action)
            new_next = ns_mean
            if next_state_threshold is not None:
                accepted &= ns_std.mean(-1) < next_state_threshold
        return mean, new_next, accepted


class _Stacked(nn.Module):
    """K frozen ensembles of E members with their own normalisers, evaluated together.

    The first layer reads each ensemble's normalised input once: one (K, M, in) x (K, in, E*H)
    bmm instead of copying the input E times; a width-1 output layer is a second bmm with the
    E output units as one block-diagonal (E*H, E) matrix per ensemble. Both avoid the (K, M, E, H)
    temporaries that made relabelling a third of a quickstart distillation step (docs/benchmarks.md).
    """

    def __init__(self, ensembles: list[PredictionEnsemble]):
        super().__init__()
        from mtbrl.nets import concat_ensembles

        self.k, self.e = len(ensembles), ensembles[0].cfg.members
        self.target = ensembles[0].target
        net = concat_ensembles([m.net for m in ensembles]).requires_grad_(False)
        first, self.rest = net.layers[0], net.layers[1:]
        k, e, (in_dim, hidden) = self.k, self.e, first.weight.shape[1:]
        device = first.weight.device
        self.register_buffer("w0", first.weight.detach().view(k, e, in_dim, hidden)
                             .permute(0, 2, 1, 3).reshape(k, in_dim, e * hidden).contiguous())
        self.register_buffer("b0", first.bias.detach().view(k, 1, e * hidden).contiguous())
        last = self.rest[-1]
        self.width_one = len(self.rest) == 1 and last.weight.shape[-1] == 1
        if self.width_one:  # (s, a) -> H -> 1: the E output units as one block-diagonal matrix
            w = last.weight.detach().view(k, e, hidden)
            block = torch.zeros(k, e, hidden, e, device=device)
            members = torch.arange(e, device=device)
            block[:, members, :, members] = w.permute(1, 0, 2)
            self.register_buffer("w1", block.reshape(k, e * hidden, e))
            self.register_buffer("b1", last.bias.detach().view(k, 1, e).contiguous())
        for name in ("x_norm", "y_norm"):
            for stat in ("mean", "std"):
                self.register_buffer(f"{name}_{stat}", torch.stack(
                    [getattr(getattr(m, name), stat) for m in ensembles])[:, None, None])

    def forward(self, obs: torch.Tensor, action: torch.Tensor):
        k, e = self.k, self.e
        x = torch.cat([obs, action], dim=-1)  # (M, in)
        x = (x.unsqueeze(0) - self.x_norm_mean[:, 0]) / self.x_norm_std[:, 0]  # (K, M, in)
        h = torch.bmm(x, self.w0).add_(self.b0).relu_()  # (K, M, E*H); no expanded bias copy
        m = x.shape[1]
        if self.width_one:  # one bmm, no (K, M, E, H) product
            y = torch.baddbmm(self.b1, h, self.w1).permute(0, 2, 1).unsqueeze(-1)  # (K, E, M, 1)
        else:
            h = h.view(k, m, e, -1).permute(0, 2, 1, 3).reshape(k * e, m, -1)
            for layer in self.rest[:-1]:
                h = layer(h).relu_()
            y = self.rest[-1](h).view(k, e, m, -1)
        y = y * self.y_norm_std + self.y_norm_mean
        if self.target == "next_state":
            y = obs + y
        std = y.std(1) if e > 1 else torch.zeros_like(y[:, 0])  # unbiased, as mean_std
        return y.mean(1), std
