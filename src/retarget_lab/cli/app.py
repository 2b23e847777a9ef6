"""`retarget-lab`: the Hydra app. One run = one experiment; `-m` sweeps.

Thin on purpose: compose the config, build the session, call `run_experiment`, save what it returns. All the
work happens in plain functions that a notebook can call without Hydra.
"""

from __future__ import annotations

import fcntl
import inspect
import logging
import os
import shutil
import stat
import sys
from contextlib import contextmanager
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from hydra.utils import get_method
from omegaconf import DictConfig, OmegaConf, read_write

from retarget_lab import __version__
from retarget_lab.checks import boolean, unknown_option
from retarget_lab.cli.configs import CONF_DIR, CONF_PACKAGE, help_text, sweeps_root  # noqa: F401 - CONF_DIR re-exported
from retarget_lab.cli.overrides import check_overrides, check_resolves, hydra_errors_as_one_line
from retarget_lab.defaults import top_defaults
from retarget_lab.errors import EXIT_USAGE, RetargetError, exit_on_error, few
from retarget_lab.evaluation.uncertainty import bootstrap_interval
from retarget_lab.experiments.options import check_config
from retarget_lab.experiments.options import seed as check_seed
from retarget_lab.io.run_files import (
    CURVES,
    METRICS,
    PREDICTIONS,
    SHAPE_SEARCH,
    check_curves_format,
    save_result,
    shared_mode,
    unwritable_dir,
    write_json,
)
from retarget_lab.pipeline.session import CaptureSession

log = logging.getLogger("retarget_lab")


def load_data(data: DictConfig) -> CaptureSession:
    """Call the `data._target_` factory with the other `data.*` keys (not `hydra.utils.instantiate`, which would
    wrap our one-line errors in its own exception)."""
    spec = OmegaConf.to_container(data, resolve=True)
    target = spec.pop("_target_")
    try:
        factory = get_method(target)
    except Exception:
        raise RetargetError("data._target_", f"cannot import {target!r}") from None
    known = factory_options(factory)
    if known is not None:  # `data.sed`: named, not a TypeError deep in the factory, nor ignored
        unknown_option("data.", spec, known)
    try:
        inspect.signature(factory).bind(**spec)
    except TypeError as err:
        raise RetargetError("data", f"{target}: {err}") from None
    if "seed" in spec:  # the factories draw from numpy with it
        spec["seed"] = check_seed("data.seed", spec["seed"])
    return factory(**spec)


def factory_options(factory) -> list[str] | None:
    """The keyword arguments a data factory takes: its own, and those of the function its `**knobs` go to
    (`factory.forwards_to`)."""
    known: list[str] = []
    while factory is not None:
        params = inspect.signature(factory).parameters.values()
        known += [p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in known]
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            return known
        factory = getattr(factory, "forwards_to", None)
    return None  # **kwargs that go nowhere declared: any key may be the factory's


def added_keys(overrides) -> set[str]:
    """The top-level keys a command line adds (`+key=`, `++key=`): an unknown one there is a typo, where a sweep
    file's own helper key (`network`, `pairing`) is not, even when an override replaces what read it."""
    return {o.partition("=")[0].lstrip("+").split(".")[0] for o in overrides if o.startswith("+")}


def experiment(cfg: DictConfig) -> float | dict:
    """The job: returns the objective (overall MSE of `cfg.objective`) for the sweeper, or, for a population
    job (`trial.batch` set by `hydra.sweeper.population=true`), every trial's outcome."""
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    check_resolves(cfg, list(cfg.keys()))  # `data.path=${oc.env:UNSET}`: one line naming the option, not Hydra's
    check_curves_format(cfg.curves_format)  # before training, not after
    # every option's type and range, and no unknown key (one an interpolation reads is a sweep file's helper)
    added = added_keys(HydraConfig.get().overrides.task)
    check_config(OmegaConf.to_container(cfg, resolve=True), OmegaConf.to_container(cfg, resolve=False), added)
    # sweep_jobs is imported here, not at the top: torch and scikit-learn take ~3 s to import, and a run
    # that stops at its data (a bad file, a missing folder) should say so at once.
    if cfg.trial.get("batch") is not None:
        from retarget_lab.experiments.sweep_jobs import run_batch

        if OmegaConf.is_list(cfg.objective):  # a population trial returns one value (the sweeper refuses too)
            raise RetargetError("objective", "a list (several objectives) cannot be combined with population sweeps")

        return run_batch(cfg, out_dir, load_data=lambda data: load_data(OmegaConf.create(data)), save=save_run)
    with claim_run_dir(out_dir, bool(cfg.overwrite), HydraConfig.get().mode == RunMode.RUN):
        session = load_data(cfg.data)
        from retarget_lab.data.poses import select_poses  # the poses.* options: which training labels to fit on
        from retarget_lab.experiments.sweep_jobs import run_trial

        session = select_poses(session, **OmegaConf.to_container(cfg.get("poses") or {}, resolve=True))

        return run_trial(OmegaConf.to_container(cfg, resolve=True), session, out_dir, save_run)


RUN_FILES = ("config.json", METRICS, CURVES, "curves.csv", PREDICTIONS, SHAPE_SEARCH)
LOCK = ".runlock"  # not ".*.*": the temporary names of atomic writes
_HELD: dict[Path, int] = {}  # run dir -> the descriptor of its flocked LOCK, held until the run ends


class RunDirClaim(Callback):
    """Claims a plain run's `hydra.run.dir` in Hydra's on_run_start, which Hydra calls before its run_job creates
    the folder, opens the job log and writes `.hydra/` (hydra-core 1.3): a refused run changes nothing there.
    Registered in conf/config.yaml (hydra.callbacks.run_dir); sweeps have their own dirs (the sweeper's)."""

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        try:
            HydraConfig.instance().set_config(config)  # for ${hydra:...} in the dir; run_job sets it again
            out_dir = _absolute(str(OmegaConf.select(config, "hydra.run.dir")))
        except Exception:
            return  # an unresolvable dir: run_job reports it as before, and creates nothing
        with read_write(config.hydra.run):
            config.hydra.run.dir = str(out_dir)  # ${now:...} once: the dir claimed is the dir Hydra uses
        try:
            overwrite = boolean("overwrite", config.get("overwrite", False))
            claim(out_dir, overwrite)
        except RetargetError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(EXIT_USAGE)

    def on_run_end(self, config: DictConfig, **kwargs) -> None:
        release(Path(str(config.hydra.run.dir)))


@contextmanager
def claim_run_dir(out_dir: Path, overwrite: bool, plain_run: bool = True):
    """The run dir for the experiment: claimed already by RunDirClaim (the app), else here (an app whose config
    lacks the callback); released at the end either way."""
    if not plain_run or _absolute(out_dir) in _HELD:
        yield
        return
    claim(out_dir, overwrite)
    try:
        yield
    finally:
        release(out_dir)


def claim(out_dir: Path, overwrite: bool) -> None:
    """One run per run dir: a run still going (it holds an flock on LOCK) always stops this one; a finished one
    (metrics.json) does unless `overwrite`, which first removes its results so no file of it is left beside the
    new run's. LOCK must be a regular file: a FIFO would block the open, a folder fail it."""
    out_dir = _absolute(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RetargetError("hydra.run.dir", f"cannot create {out_dir}: {err.strerror}") from None
    fd = _open_lock(out_dir / LOCK)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RetargetError("hydra.run.dir", f"{out_dir} is in use by a run still going") from None
    if (out_dir / METRICS).exists() and not overwrite:
        os.close(fd)
        raise RetargetError(
            "hydra.run.dir", f"{out_dir} holds a finished run; choose another folder or pass overwrite=true"
        )
    if (out_dir / METRICS).exists():
        for name in RUN_FILES:  # metrics.json first: the folder no longer looks complete
            (out_dir / name).unlink(missing_ok=True)
        shutil.rmtree(out_dir / "model", ignore_errors=True)
    _HELD[out_dir] = fd


def release(out_dir: Path) -> None:
    fd = _HELD.pop(_absolute(out_dir), None)
    if fd is not None:
        os.close(fd)  # closing the descriptor drops the flock


def _absolute(path: str | Path) -> Path:
    return Path(os.path.abspath(path))  # as Hydra's run_job names hydra.runtime.output_dir ("a/../b" is "b")


def _open_lock(path: Path) -> int:
    """LOCK opened without following a link and without blocking on a FIFO, and checked to be a regular file."""
    kind = _kind(path)
    if kind is None:
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
        try:
            fd = os.open(path, flags, shared_mode())
        except OSError as err:
            kind = _kind(path) or err.strerror  # replaced between the check and the open: say what it is now
        else:
            if stat.S_ISREG(os.fstat(fd).st_mode):
                return fd
            os.close(fd)
            kind = _kind(path)
    raise RetargetError("hydra.run.dir", f"{path} is not a regular file ({kind}); remove it")


def _kind(path: Path) -> str | None:
    """What `path` is when it is not a regular file (None: a regular file or nothing)."""
    try:
        mode = path.lstat().st_mode
    except FileNotFoundError:
        return None
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO")):
        if test(mode):
            return name
    return None if stat.S_ISREG(mode) else "a socket or device"


def save_run(result, config: dict, out_dir: Path, session: CaptureSession) -> dict:
    """Write a run's files (config.json, model/, then save_result's, metrics.json last); its trial attrs."""
    from retarget_lab.experiments.provenance import provenance
    from retarget_lab.io.model_files import save_retargeter

    result.metrics["provenance"] = provenance(session)  # code, environment and data behind the numbers
    write_json(out_dir / "config.json", config)
    save_retargeter(
        result.retargeter,
        out_dir / "model",
        meta={"units": session.units, "rate": session.rate, "session": session.name} | postprocess_meta(result),
    )
    curves_format = config.get("curves_format", top_defaults()["curves_format"])
    save_result(result, out_dir, curves_format)  # last: metrics.json marks the run complete
    log.info("%s", summary(result.metrics, session))
    log.info("outputs: %s", out_dir)
    from retarget_lab.reports.tables import config_attrs

    return trial_attrs(result.metrics) | config_attrs(config)  # config/<key>: reports without the job folder


def postprocess_meta(result) -> dict:
    """The run's postprocess for model.json's meta, so `retarget-lab-retarget` applies it to a take; nothing for
    none (a default run's model folder is what it was before postprocess existed)."""
    from retarget_lab.io.model_files import POSTPROCESS_META  # torch and scikit-learn: imported when saving

    post = result.metrics.get("postprocess") or {"name": "none"}
    return {} if post["name"] == "none" else {POSTPROCESS_META: post}


def trial_attrs(metrics: dict) -> dict:
    """The flat metrics a sweep stores with each trial: mse/<split>/<region>, baseline and PCA counts."""
    attrs = {f"mse/{split}/{region}": v for split, table in metrics["mse"].items() for region, v in table.items()}
    attrs |= {f"baseline_mse/{s}/{r}": v for s, t in metrics["baseline_mse"].items() for r, v in t.items()}
    attrs |= {f"pca_components/{r}": n for r, n in metrics["pca_components"].items()}
    attrs["fit_seconds"] = metrics["fit_seconds"]
    return attrs | frame_error_attrs(metrics)


def frame_error_attrs(metrics: dict) -> dict:
    """frame_errors/<split>/<region>: the per-frame squared errors (lists) behind mse/<split>/<region>, and
    frame_keys/<split>/take, frame_keys/<split>/frame: those frames' takes and frame numbers, so the report can
    put the same interval on a trial's MSE when its job folder is out of reach; the warnings."""
    attrs = {f"frame_errors/{s}/{r}": list(v) for s, t in metrics.get("frame_errors", {}).items() for r, v in t.items()}
    keys = metrics.get("frame_keys") or {}
    attrs |= {f"frame_keys/{s}/{k}": list(v) for s, t in keys.items() for k, v in t.items()}
    if metrics.get("warnings"):
        attrs["warnings"] = list(metrics["warnings"])
    return attrs


def job(cfg: DictConfig) -> float:
    try:
        return experiment(cfg)
    except RetargetError as err:
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            raise  # the sweeper records it as the trial's failure reason and goes on
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def check_job(job_cfg: DictConfig) -> None:
    """What `experiment` checks before any work, on one job config the sweeper composed before any trial
    (it calls a task function's `check_job`): a wrong option stops the sweep with one line instead of failing
    every trial. A value that resolves only inside a job (`${hydra.job.num}`) is left to the job."""
    keys = [k for k in job_cfg if k != "hydra"]
    try:
        config = {
            k: OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v
            for k in keys
            for v in [job_cfg[k]]
        }
    except Exception:  # noqa: BLE001 - an interpolation for the job to resolve (check_resolves named the definite ones)
        return
    raw = OmegaConf.to_container(job_cfg, resolve=False)
    added = added_keys(OmegaConf.select(job_cfg, "hydra.overrides.task", default=None) or [])
    check_config(config, {k: raw[k] for k in keys}, added)
    spec = dict(config.get("data") or {})
    target = spec.pop("_target_", None)
    if isinstance(target, str):
        try:
            factory = get_method(target)
        except Exception:  # noqa: BLE001 - the job says so (load_data)
            return
        known = factory_options(factory)
        if known is not None:
            unknown_option("data.", spec, known)


job.check_job = check_job  # type: ignore[attr-defined]
_hydra_entry = hydra.main(version_base="1.3", config_path=f"pkg://{CONF_PACKAGE}", config_name="config")(job)


@exit_on_error
def main() -> None:
    # --version and --help are ours (Hydra's would print Hydra's version and "app is powered by Hydra"); Hydra's
    # own help stays at --hydra-help
    if "--version" in sys.argv[1:]:
        print(f"retarget-lab {__version__}")
        return
    if {"--help", "-h"} & set(sys.argv[1:]):
        print(help_text(sys.argv[1:]))
        return
    check_overrides(sys.argv[1:])  # a malformed sweep expression: one line and exit 2, before Hydra starts
    check_run_dir(sys.argv[1:])
    # conf/config.yaml adds ${oc.env:RETARGET_LAB_ROOT} to the search path: default it to the shipped sweeps' root
    # so that `retarget-lab -m +sweeps=...` works from any working directory, in any install.
    os.environ.setdefault("RETARGET_LAB_ROOT", str(sweeps_root()))
    try:
        # composition and interpolation errors: one line, exit 2
        with hydra_errors_as_one_line(sys.argv[1:], CONF_PACKAGE):
            _hydra_entry()
    except KeyboardInterrupt:  # Ctrl-C outside a sweep's loop (which ends with its own line): no traceback
        print("interrupted", file=sys.stderr)
        sys.exit(130)


def check_run_dir(argv: list[str]) -> None:
    """A `hydra.run.dir=` that cannot be created (below a regular file, in a read-only folder) as one line and exit
    status 2: Hydra creates the folder before the app runs and reports a failure as a traceback."""
    if "-m" in argv or "--multirun" in argv:
        return  # the sweeper checks hydra.sweep.dir
    for arg in argv:
        key, _, value = arg.partition("=")
        if key.lstrip("+") != "hydra.run.dir" or not value:
            continue
        path = Path(value.split("${", 1)[0] or ".").expanduser().absolute()
        problem = unwritable_dir(path)
        if problem:
            raise RetargetError("hydra.run.dir", f"cannot create {value}: {problem}")


def frame_counts(metrics: dict) -> str:
    """'33 train, 9 val, 8 of 9 test frames; 1 test frame unstable: neutral:802' (frames with a missing marker
    are left out of every metric, the baseline's included, and named; those left out for another reason say
    it: '31 of 33 train frames; 2 train frames left out: facs:516 (Chin at the origin), ...')."""
    counts, notes = [], []
    for split, n in metrics["n_frames"].items():
        total = metrics.get("n_labelled", {}).get(split, n)
        counts.append(f"{n} {split}" if n == total else f"{n} of {total} {split}")
        left_out = metrics.get("unstable_frames", {}).get(split) or []
        why = metrics.get("excluded_frames", {}).get(split) or {}
        if left_out and any(why.get(n, "missing markers") != "missing markers" for n in left_out):
            named = [f"{n} ({why.get(n, 'missing markers')})" for n in left_out]
            notes.append(f"{len(left_out)} {split} frame{'s' * (len(left_out) > 1)} left out: {few(named)}")
        elif left_out:
            notes.append(f"{len(left_out)} {split} frame{'s' * (len(left_out) > 1)} unstable: {few(left_out)}")
    return "; ".join([", ".join(counts) + " frames", *notes])


def summary(metrics: dict, session: CaptureSession) -> str:
    """A table a reader can check at a glance: the model's MSE beside the mean predictor's."""
    splits = [s for s in ("train", "val", "test") if s in metrics["mse"]]
    regions = [*metrics["regions"], "overall"] if len(metrics["regions"]) > 1 else metrics["regions"]
    head = (
        f"{'region':<10}"
        + "".join(f"{s:>11}" for s in splits)
        + "".join(f"{'mean ' + s:>13}" for s in splits if s != "train")
    )
    lines = [f"{metrics['model']} on {session.name!r}: {frame_counts(metrics)} (MSE in weight units)", head]
    for r in regions:
        key = r if r in metrics["mse"][splits[0]] else "overall"
        lines.append(
            f"{r:<10}"
            + "".join(f"{metrics['mse'][s][key]:>11.5f}" for s in splits)
            + "".join(f"{metrics['baseline_mse'][s][key]:>13.5f}" for s in splits if s != "train")
        )
    lines += intervals(metrics, regions)
    if "shape" in metrics:
        eps = ", ".join(f"{r} {v['epsilon']:.3g}" for r, v in metrics["shape"].items() if v["epsilon"] is not None)
        if eps:
            on = next(iter(metrics["shape"].values()))["selected_on"]
            lines.append(f"shape parameter (selected on {on}{', optimistic' if on == 'test' else ''}): {eps}")
    if "ann" in metrics:
        lines.append("hidden layers: " + ", ".join(f"{r} {v['hidden_layers']}" for r, v in metrics["ann"].items()))
    lines.append("PCA components: " + ", ".join(f"{r} {n}" for r, n in metrics["pca_components"].items()))
    lines += face_lines(metrics)
    lines.append(f"objective ({metrics['objective_split']} MSE): {metrics['objective']:.5f}")
    return "\n".join(lines)


def face_lines(metrics: dict) -> list[str]:
    """The postprocess (when not none), the active weights per labelled frame beside the labels' and the
    roughness beside the truth's (pipeline.postprocess, evaluation.every_frame)."""
    lines = []
    post = metrics.get("postprocess") or {"name": "none"}
    if post["name"] != "none":
        lines.append("postprocess: " + " ".join([post["name"], *(f"{k}={v}" for k, v in post.items() if k != "name")]))
    active = metrics.get("active_weights") or {}
    split = "test" if "test" in active else metrics.get("objective_split")
    if isinstance(active.get(split), dict) and active[split]["pred"] is not None:
        lines.append(
            f"active weights per {split} frame (> {active['threshold']:g}): {active[split]['pred']:.1f} "
            f"(labels {active[split]['label']:.1f})"
        )
    rough = metrics.get("roughness") or {}
    if rough.get("pred") is not None and rough.get("truth") is not None:
        lines.append(
            f"roughness, every frame (mean |2nd difference|): {rough['pred']:.5f} (truth {rough['truth']:.5f})"
        )
    return lines


def intervals(metrics: dict, regions: list[str]) -> list[str]:
    """Each val / test MSE's 95 % bootstrap interval, naming what it resampled: with 9 labelled frames a region's
    MSE can move by half its value on another draw of the frames, and the table alone does not show it; with
    neighbouring frames of one take (the rig session's blocks) their correlated errors are resampled together
    (`uncertainty.bootstrap_interval`; metrics["frame_keys"] gives each frame's take and frame number)."""
    lines = []
    for split, per_region in (metrics.get("frame_errors") or {}).items():
        keys = (metrics.get("frame_keys") or {}).get(split) or {}
        found = {}
        for r in regions:
            errors = np.array([np.nan if e is None else e for e in per_region.get(r, [])], dtype=float)
            if np.isfinite(errors).any():
                found[r] = bootstrap_interval(errors, keys.get("take"), keys.get("frame"))
        if found:
            units = {iv.unit for iv in found.values()}
            shared = len(units) == 1
            parts = [f"{r} [{iv[0]:.5f}, {iv[1]:.5f}]" + ("" if shared else f" ({iv.unit})") for r, iv in found.items()]
            head = f"{split} MSE 95 % CI" + (f" ({units.pop()})" if shared else "")
            lines.append(f"{head}: " + ", ".join(parts))
    return lines


if __name__ == "__main__":
    main()
