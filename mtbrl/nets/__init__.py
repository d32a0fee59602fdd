"""Networks: MLPs, batched ensembles, the BCQ VAE and the task inference module."""

from mtbrl.nets.context import (ContextEncoder, Gaussian, kl_divergence, kl_standard_normal,
                                product_of_gaussians, standard_normal)
from mtbrl.nets.device import autocast, module_device, resolve_device
from mtbrl.nets.ensemble import EnsembleLinear, EnsembleMLP, concat_ensembles
from mtbrl.nets.mlp import MLP, adam, soft_update
from mtbrl.nets.vae import ConditionalVAE

__all__ = ["MLP", "adam", "soft_update", "EnsembleLinear", "EnsembleMLP", "concat_ensembles", "ConditionalVAE",
           "ContextEncoder", "Gaussian", "kl_divergence", "kl_standard_normal",
           "product_of_gaussians", "standard_normal", "autocast", "module_device", "resolve_device"]
