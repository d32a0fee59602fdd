"""Networks: MLPs, batched ensembles, the BCQ VAE, the task inference module, input standardisation."""

from mtbrl.nets.context import (ContextEncoder, Gaussian, kl_divergence, kl_standard_normal,
                                product_of_gaussians, standard_normal)
from mtbrl.nets.device import autocast, module_device, resolve_device, resolve_precision
from mtbrl.nets.ensemble import EnsembleLinear, EnsembleMLP, concat_ensembles
from mtbrl.nets.mlp import MLP, adam, soft_update
from mtbrl.nets.standardise import (Standardiser, fit_if_standardiser, fold_into_first_layer,
                                    identity_where_missing, standardiser)
from mtbrl.nets.vae import ConditionalVAE

__all__ = ["MLP", "adam", "soft_update", "EnsembleLinear", "EnsembleMLP", "concat_ensembles", "ConditionalVAE",
           "ContextEncoder", "Gaussian", "kl_divergence", "kl_standard_normal",
           "product_of_gaussians", "standard_normal", "Standardiser", "fit_if_standardiser", "fold_into_first_layer",
           "identity_where_missing",
           "standardiser", "autocast", "module_device", "resolve_device", "resolve_precision"]
