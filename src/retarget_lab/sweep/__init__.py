"""Optuna without Hydra: storages, trial reporting, the trial ledger, identity and the sweep console."""
