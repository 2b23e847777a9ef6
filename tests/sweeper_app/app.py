"""A toy Hydra app for the sweeper tests: emulates training that reports a decreasing loss per epoch."""

from __future__ import annotations

import sys
import time

import hydra
import optuna
from omegaconf import DictConfig

from retarget_lab.cli.overrides import check_overrides
from retarget_lab.errors import exit_on_error
from retarget_lab.sweep.trial import open_reporter


def loss_at(cfg: DictConfig, epoch: int) -> float:
    level = (cfg.x - 2.0) ** 2 + (1.0 if cfg.opt == "sgd" else 0.0) + 0.01 * sum(cfg.layers)
    return level + 1.0 / (epoch + 1)


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def run(cfg: DictConfig) -> float:
    if cfg.mode == "raise":
        raise RuntimeError("the toy job was told to fail")
    if cfg.mode == "prune":
        raise optuna.TrialPruned("the toy job was told to prune")
    with open_reporter(cfg.trial) as reporter:
        for epoch in range(cfg.epochs):
            time.sleep(cfg.sleep)
            loss = loss_at(cfg, epoch)
            reporter.report(epoch, loss)
            if reporter.should_prune():
                raise optuna.TrialPruned(f"pruned at epoch {epoch}")
        reporter.set_user_attrs({"final_loss": loss, "epochs_trained": cfg.epochs})
    if cfg.mode == "two":  # two objectives: the loss and the epochs (cost) it took
        return [loss, float(cfg.epochs)]
    return float("nan") if cfg.mode == "diverge" else loss


@exit_on_error
def main() -> None:
    """The console entry: what the real app does too (see the sweeper's docs)."""
    check_overrides(sys.argv[1:])
    run()


if __name__ == "__main__":
    main()
