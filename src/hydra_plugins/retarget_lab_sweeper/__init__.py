"""retarget_lab's Hydra sweeper on current Optuna: select it with `hydra/sweeper=retarget_optuna`.

Hydra imports every public module of this package at each start-up to discover plugins, so only `config.py`
and the thin `sweeper.py` are public; the Optuna work lives in the `_`-prefixed modules, imported on first
use.
"""
