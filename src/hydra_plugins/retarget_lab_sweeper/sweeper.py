"""The Hydra Sweeper plugin: a thin shell whose work lives in `_sweep` (kept out of Hydra's start-up scan)."""

from __future__ import annotations

import signal
import sys
from typing import Any

from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig

from retarget_lab.errors import exit_on_error

from ._grid import register, say_grids

register()  # ${ann_grid:}: sweep files' grids from their session (Hydra resolves them at sweep start)

EXIT_INTERRUPTED = 128  # + the signal's number, as a shell reports a command it stopped: Ctrl-C 130, SIGTERM 143


class RetargetOptunaSweeper(Sweeper):
    """Runs the study described by `RetargetOptunaSweeperConf`, one launcher call per batch of trials."""

    def __init__(self, **conf: Any) -> None:
        self.conf = conf

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        from ._sweep import OptunaSweep

        say_grids(config)  # the grids Hydra's resolve of hydra.sweeper built (sweeps/ann_search.yaml's ${ann_grid:})
        self.sweep_impl = OptunaSweep(
            self.conf, hydra_context=hydra_context, task_function=task_function, config=config
        )

    # Hydra reports any exception from a sweeper as a traceback and exit status 1; a SystemExit passes
    # through untouched, so bad input becomes one `error: ...` line and status 2 here, whatever the app.
    @exit_on_error
    def sweep(self, arguments: list[str]) -> None:
        from ._sweep import Interrupted

        try:
            self.sweep_impl.run(arguments)
        except (Interrupted, KeyboardInterrupt) as err:
            n, signum, missing = err.args if isinstance(err, Interrupted) else (0, signal.SIGINT, "")
            print(
                f"interrupted: {n} running trial{'s' * (n != 1)} marked FAIL (interrupted); "
                f"re-run the same command to resume{missing}",
                file=sys.stderr,
                flush=True,
            )
            sys.exit(EXIT_INTERRUPTED + signum)
