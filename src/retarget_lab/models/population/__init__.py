"""The population trainer: many small MLPs trained at once (trainer), in buckets (plan, bucket), on numpy or torch."""

from retarget_lab.models.population.trainer import NetSpec, PopulationCallback, PopulationResult, train_population

__all__ = ["NetSpec", "PopulationCallback", "PopulationResult", "train_population"]
