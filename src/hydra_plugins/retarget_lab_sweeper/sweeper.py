"""The Hydra Sweeper plugin: a thin shell whose work lives in `_sweep` (kept out of Hydra's start-up scan)."""

from __future__ import annotations

import importlib.util
import signal
import sys
import types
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


# hydra-optuna-sweeper's class path, which sweep files written for it name (`hydra.sweeper._target_`). Hydra finds
# a plugin by `f"{cls.__module__}.{cls.__name__}"` of each class its scan meets (Plugins._register), then imports
# that path again to build it (hydra.utils.instantiate). So this subclass carries that path, and the path is made
# importable as a module holding it: such a file runs this sweeper instead of a 16-line "Error locating target".
# Only where hydra-optuna-sweeper is not installed (it needs Optuna < 3, this project Optuna >= 4): its own class,
# where it is, is left alone.
HYDRA_OPTUNA_SWEEPER = "hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper"


class OptunaSweeper(RetargetOptunaSweeper):
    """`RetargetOptunaSweeper` under hydra-optuna-sweeper's class path."""


def _alias_hydra_optuna_sweeper() -> None:
    module_name, _, class_name = HYDRA_OPTUNA_SWEEPER.rpartition(".")
    package_name, _, leaf = module_name.rpartition(".")
    if package_name in sys.modules or importlib.util.find_spec(package_name) is not None:
        return  # the real plugin
    package, module = types.ModuleType(package_name), types.ModuleType(module_name)
    package.__path__ = []  # a package that holds nothing on disk
    setattr(package, leaf, module)
    OptunaSweeper.__module__, OptunaSweeper.__qualname__ = module_name, class_name
    setattr(module, class_name, OptunaSweeper)
    sys.modules[package_name], sys.modules[module_name] = package, module
    setattr(sys.modules[package_name.partition(".")[0]], package_name.rpartition(".")[2], package)


_alias_hydra_optuna_sweeper()
