"""The job side of a sweep: report per-epoch values to the job's Optuna trial and learn whether to stop early.

The `retarget_optuna` sweeper fills a job's config block `trial` with `storage` (a URL), `study` (a name) and
`id` (the trial's id in the storage); the block also holds `report_every`. `open_reporter(cfg.trial)` turns
those plain values into a `TrialReporter` that reaches the trial through the storage, so it works in whichever
process runs the job: the sweeper's own (Hydra's basic launcher), a joblib worker, or a SLURM node. Outside a
sweep (`id` is null) it returns a `NullReporter` whose methods do nothing, so the training code is the same.

A job that decides to stop raises `optuna.TrialPruned`; the sweeper records the trial as PRUNED.

Writes per trial are bounded: `report` writes one intermediate value every `report_every`-th step plus the
last step reported (written by `close`, i.e. when the `with` block ends), so at most
ceil(steps / report_every) + 1 rows; `set_user_attrs` writes one row per key. `should_prune` only reads, only
right after a step that was written, and not at all when the study has no pruner.

Every write is a database transaction, and on SQLite every commit waits for the disk (2-20 ms here). A
reporter opened with `deferred=True` queues its writes instead, and `flush(reporters)` writes the queues of
many trials in ONE transaction (`write_trials`): a population job reports all its trials' epoch in one
commit, and stores all their metrics in another.

No Hydra here: a notebook can build a reporter from hand-written values.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import sys
import uuid
from collections.abc import Mapping, Sequence
from typing import Any
from urllib.parse import quote, quote_plus

import optuna
from optuna.pruners import BasePruner, HyperbandPruner, MedianPruner, NopPruner
from optuna.storages import BaseStorage, InMemoryStorage, RDBStorage
from optuna.storages.journal import JournalFileBackend, JournalStorage
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, SQLAlchemyError

from retarget_lab.errors import RetargetError
from retarget_lab.sweep import optuna_private
from retarget_lab.sweep.journal import journal_lock, repair_torn_tail

JOURNAL_PREFIX = "journal:"  # the project's older spelling of a journal file, kept as an alias
JOURNAL_SUFFIXES = (".log", ".journal")  # a plain path ending so is a journal file (as optuna-dashboard reads it)
MEMORY_PREFIX = "inmemory:"  # hydra.sweeper.storage: null -- a study in the sweeper's memory (see memory_storage)
STORAGE_ENV = "RETARGET_LAB_STORAGE"  # the storage URL from the environment (keeps a password off command lines)
MASK = "***"
PRUNER_ATTR = "pruner"  # study user attr: the pruner spec, written by the sweeper, read by every job
PRUNERS = ("median", "hyperband", "none")
# Query parameters that carry a secret (libpq's password and sslpassword, tokens of cloud databases' drivers).
SECRET_KEYS = frozenset(
    {"password", "passwd", "pwd", "pass", "sslpassword", "secret", "token", "access_token", "auth_token", "api_key"}
)
_PLACEHOLDER = "RETARGETLABMASKED"  # rendered in place of each secret, then replaced by MASK (no %-escaping)
_MEMORY: dict[str, BaseStorage] = {}
_FALLBACKS: list[BaseException] = []  # why batched writes fell back to the setters (the first, once logged)
log = logging.getLogger("retarget_lab")


def interrupted_by(err: BaseException | None) -> bool:
    """Whether `err` is, or was raised while handling, a KeyboardInterrupt: a library whose clean-up fails
    during Ctrl-C turns the interrupt into another exception, which must not pass for a trial's failure."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def storage_kind(url: str) -> str:
    """'rdb' (sqlite:///PATH, postgresql://...), 'journal' (a path ending .log or .journal, or journal:PATH) or
    'memory'; ValueError for anything else."""
    if url.startswith(MEMORY_PREFIX):
        return "memory"
    if url.startswith(JOURNAL_PREFIX) or ("://" not in url and url.endswith(JOURNAL_SUFFIXES)):
        return "journal"
    if "://" in url:
        return "rdb"
    raise ValueError(
        f"'{url}' is neither a database URL (sqlite:///PATH, postgresql://...) nor a journal file "
        f"(a path ending in {' or '.join(JOURNAL_SUFFIXES)})"
    )


def journal_path(url: str) -> str:
    """The file of a journal storage URL (plain path or journal:PATH)."""
    return url[len(JOURNAL_PREFIX) :] if url.startswith(JOURNAL_PREFIX) else url


def _parsed(url: str) -> URL | None:
    """`url` parsed as SQLAlchemy parses it to connect (None for a journal file, memory or a non-URL)."""
    if "://" not in url or url.startswith(MEMORY_PREFIX):
        return None
    try:
        return make_url(url)
    except (ArgumentError, ValueError):
        return None


def _masked_url(parsed: URL) -> tuple[URL, list[str]]:
    """`parsed` with every secret replaced by the placeholder, and the secrets. A raw `@` in the password makes
    SQLAlchemy split at the first `@` (host 'rest@db'): the part of the host before its last `@` is password."""
    secrets, host = [], parsed.host
    password = parsed.password
    if host and "@" in host:
        extra, _, host = host.rpartition("@")
        password = f"{password or ''}@{extra}"
    if password:
        secrets.append(str(password))
    query = {}
    for key, value in parsed.query.items():
        if key.lower() in SECRET_KEYS:
            values = [value] if isinstance(value, str) else list(value)
            secrets += [v for v in values if v]
            value = _PLACEHOLDER
        query[key] = value
    masked = parsed.set(host=host, query=query, password=_PLACEHOLDER if password else parsed.password)
    return masked, secrets


def url_secrets(url: str) -> list[str]:
    """The secrets of storage URL `url` (its password, secret query parameters), as given and %-decoded."""
    parsed = _parsed(url)
    if parsed is None:
        return []
    decoded = _masked_url(parsed)[1]
    forms = set(decoded)
    for secret in decoded:
        forms |= {quote(secret, safe=""), quote_plus(secret), quote(secret)}
    userinfo = url.split("://", 1)[1].split("?", 1)[0].rpartition("@")[0]
    if ":" in userinfo:  # the password exactly as written (partly %-escaped, say)
        forms.add(userinfo.partition(":")[2])
    return sorted((f for f in forms if f and f != MASK), key=len, reverse=True)  # the longest first


def mask_url(url: str) -> str:
    """`url` with every secret replaced by ***, found by parsing it as SQLAlchemy does (`make_url`): the
    password (with any `/`, `@`, `:` or %-escape in it) and secret query parameters (`?password=`). For every
    message, log, job config and the study. A URL without a secret is returned as it is."""
    parsed = _parsed(url)
    if parsed is None:
        return url
    masked, secrets = _masked_url(parsed)
    if not secrets:
        return url
    return masked.render_as_string(hide_password=False).replace(_PLACEHOLDER, MASK)


def check_url(url: str, where: str) -> None:
    """A password with a raw `@` makes SQLAlchemy connect to host 'rest-of-password@host': refused, masked."""
    parsed = _parsed(url)
    if parsed is not None and "@" in (parsed.host or ""):
        raise RetargetError(where, f"{mask_url(url)}: the password holds a raw '@'; write it %-escaped, as %40")


def scrub(text: str, url: str) -> str:
    """`text` (a message about `url`) with `url`'s secrets masked wherever they appear."""
    text = text.replace(url, mask_url(url))
    for secret in url_secrets(url):
        text = text.replace(secret, MASK)
    return text


def unmask_url(url: str) -> str:
    """The full URL behind a masked one: $RETARGET_LAB_STORAGE, when its masked form is `url`."""
    if MASK not in url or mask_url(url) != url:
        return url
    full = os.environ.get(STORAGE_ENV, "")
    if full and mask_url(full) == url:
        return full
    raise RetargetError(
        "trial.storage", f"{url} has a masked password: set {STORAGE_ENV} to the full URL where the job runs"
    )


def memory_storage() -> str:
    """A new in-memory storage and its URL: reachable by jobs in this process only (Hydra's basic launcher)."""
    url = f"{MEMORY_PREFIX}{uuid.uuid4().hex}"
    _MEMORY[url] = InMemoryStorage()
    return url


def open_storage(url: str) -> BaseStorage:
    """The Optuna storage behind `url` (see storage_kind; a masked password is taken from $RETARGET_LAB_STORAGE).

    Cached so that a sweeper and the jobs it runs in the same process share one connection pool.
    """
    if url.startswith(MEMORY_PREFIX):
        if url not in _MEMORY:
            raise RetargetError(
                "trial.storage",
                "the study is in the sweeper's memory (hydra.sweeper.storage: null), which only jobs in its own "
                "process reach (Hydra's basic launcher); give the sweep a storage URL",
            )
        return _MEMORY[url]
    return _open_storage(unmask_url(url))


@functools.cache
def _open_storage(url: str) -> BaseStorage:
    from retarget_lab.io.safefile import storage_file  # here: retarget_lab.io's imports cost 0.3 s

    if storage_kind(url) == "journal":
        storage_file(journal_path(url))  # a FIFO would block Optuna's open(); io/safefile.py
        warning = repair_torn_tail(journal_path(url))  # before Optuna replays it (or appends to a torn line)
        if warning:
            print(f"warning: {warning}", file=sys.stderr, flush=True)
        return JournalStorage(JournalFileBackend(journal_path(url), lock_obj=journal_lock(journal_path(url))))
    if url.startswith("sqlite:///"):
        storage_file(url[len("sqlite:///") :].split("?")[0])
    # SQLite serialises writers; wait for a concurrent sweep's write instead of failing at once. A database
    # server's pooled connections die when it restarts: check each before use (pre-ping), so that a server that
    # is back serves the next call instead of failing it (docs/cluster.md).
    engine_kwargs = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {"pool_pre_ping": True}
    return RDBStorage(url, engine_kwargs=engine_kwargs)


def make_pruner(spec: Mapping[str, Any] | None) -> BasePruner:
    """An Optuna pruner from the sweeper's `pruner` config (stored with the study, so every job agrees)."""
    spec = dict(spec or {})
    kind = spec.get("type", "none")
    if kind == "none":
        return NopPruner()
    if kind == "median":
        return MedianPruner(
            n_startup_trials=spec.get("n_startup_trials", 5),
            n_warmup_steps=spec.get("n_warmup_steps", 0),
            interval_steps=spec.get("interval_steps", 1),
        )
    if kind == "hyperband":
        return HyperbandPruner(
            min_resource=spec.get("min_resource", 1),
            max_resource=spec.get("max_resource", "auto"),
            reduction_factor=spec.get("reduction_factor", 3),
        )
    raise RetargetError("hydra.sweeper.pruner.type", f"unknown pruner '{kind}' (known: {', '.join(PRUNERS)})")


class NullReporter:
    """The reporter of a plain run: the same interface as `TrialReporter`, doing nothing."""

    def report(self, step: int, value: float) -> None:
        """Record `value` (e.g. the test MSE) at `step` (e.g. the epoch)."""

    def should_prune(self) -> bool:
        """Whether the pruner asks the job to stop after the latest step; the job then raises TrialPruned."""
        return False

    def set_user_attrs(self, attrs: Mapping[str, Any]) -> None:
        """Store extra metrics (JSON-serialisable values) with the trial."""

    def close(self) -> None:
        """Write what is still buffered (the last step)."""

    def __enter__(self) -> NullReporter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class TrialReporter(NullReporter):
    """Reports to the running trial `trial_id` of `study` (loaded with its pruner: `load_study`).

    deferred=True queues every write until `flush()` (or the module's `flush(reporters)`, which writes the
    queues of many reporters in one transaction)."""

    def __init__(self, study: optuna.Study, trial_id: int, report_every: int = 1, deferred: bool = False) -> None:
        if not isinstance(report_every, int) or report_every < 1:
            raise RetargetError("trial.report_every", f"must be a positive integer, got {report_every!r}")
        self.report_every, self.deferred = report_every, deferred
        self.trial_id = trial_id
        self._study = study
        self._pending: tuple[int, float] | None = None  # the latest step, when it was not written yet
        self._written = False  # whether the latest report() was written, so the pruner has news to judge
        self._values: list[tuple[int, int, float]] = []  # queued (trial_id, step, value)
        self._attrs: list[tuple[int, str, Any]] = []  # queued (trial_id, key, value)

    def report(self, step: int, value: float) -> None:
        self._written = step % self.report_every == 0
        if self._written:
            self._values.append((self.trial_id, int(step), float(value)))
            self._pending = None
            self._write()
        else:
            self._pending = (step, float(value))

    def should_prune(self) -> bool:
        if not self._written or isinstance(self._study.pruner, NopPruner):
            return False
        self.flush()  # the pruner reads the storage
        # What optuna.trial.Trial.should_prune does, but with the trial as stored: Trial keeps its own copy of
        # the intermediate values, updated only by its own report(), which the batched writes bypass.
        stored = optuna_private.storage_of(self._study).get_trial(self.trial_id)
        return self._study.pruner.prune(self._study, stored)

    def set_user_attrs(self, attrs: Mapping[str, Any]) -> None:
        self._attrs += [(self.trial_id, key, _plain(value)) for key, value in attrs.items()]
        self._write()

    def flush(self) -> None:
        """Write this reporter's queue (one transaction)."""
        flush([self])

    def close(self) -> None:
        """Write the last step (queue it, when deferred: `flush` writes it)."""
        if self._pending is not None:
            step, value = self._pending
            self._values.append((self.trial_id, int(step), value))
            self._pending = None
        self._write()

    def _write(self) -> None:
        if not self.deferred:
            self.flush()


def flush(reporters: Sequence[NullReporter]) -> None:
    """Write the queued values and attrs of all `reporters`: one transaction per storage."""
    by_storage: dict[int, list[TrialReporter]] = {}
    for r in reporters:
        if isinstance(r, TrialReporter) and (r._values or r._attrs):
            by_storage.setdefault(id(optuna_private.storage_of(r._study)), []).append(r)
    for group in by_storage.values():
        values = [v for r in group for v in r._values]
        attrs = [a for r in group for a in r._attrs]
        for r in group:
            r._values, r._attrs = [], []
        write_trials(optuna_private.storage_of(group[0]._study), values, attrs)


def write_trials(
    storage: BaseStorage, values: Sequence[tuple[int, int, float]], attrs: Sequence[tuple[int, str, Any]]
) -> None:
    """Intermediate values (trial id, step, value) and user attrs (trial id, key, value) of any trials; a later
    row for the same step or key wins, as with Optuna's setters.

    On an RDB storage in ONE transaction of a few bulk statements (`optuna_private.write_rdb`): Optuna's
    setters spend one transaction and three statements per row. On a journal file in one append of all the log
    records (`optuna_private.write_journal`): the setters append, lock and fsync once per row. If that fails (a
    trial finished meanwhile, a concurrent writer took a unique key, an Optuna whose private structures
    changed), nothing of it is kept and every row goes through Optuna's public setter instead (the rows that can
    be written are; then the first error is raised), which is logged once per process; so does any other
    storage (in memory)."""
    batched, target = None, optuna_private.rdb_backend(storage)
    if isinstance(storage, JournalStorage):
        batched, target = optuna_private.write_journal, storage
    elif target is not None:
        batched = optuna_private.write_rdb
    if batched is not None:
        try:
            batched(target, values, attrs)
            return
        except (SQLAlchemyError, RuntimeError, KeyError, AttributeError, ImportError) as err:
            _log_fallback(err)
    rows = [(storage.set_trial_intermediate_value, row) for row in values]
    rows += [(storage.set_trial_user_attr, row) for row in attrs]
    errors = []
    for setter, row in rows:
        try:
            setter(*row)
        except Exception as err:  # write the other trials' rows anyway
            errors.append(err)
    if errors:
        raise errors[0]


def create_trials(storage: BaseStorage, study_id: int, templates: Sequence[optuna.trial.FrozenTrial]) -> list[int]:
    """New trials of study `study_id` made from `templates`, as `storage.create_new_trial(study_id, template)`
    makes each; their ids. On a journal file in one append (one lock, one fsync: the sweeper's ask of a whole
    batch of grid points), else, or with an Optuna whose journal records changed, one trial at a time. A killed
    sweeper leaves the same kind of trials either way (RUNNING, owned by its dead process: discarded on resume)."""
    if isinstance(storage, JournalStorage):
        try:
            return optuna_private.create_journal_trials(storage, study_id, templates)
        except optuna_private.Unsupported as err:  # raised before anything is appended
            _log_fallback(err)
    return [storage.create_new_trial(study_id, template_trial=t) for t in templates]


def _log_fallback(err: BaseException) -> None:
    """The first fallback of this process, on the log (the others would repeat it)."""
    if _FALLBACKS:
        return
    _FALLBACKS.append(err)
    log.warning(
        "batched Optuna writes failed (%s: %s); writing row by row through Optuna's setters",
        type(err).__name__,
        " ".join(str(err).split()),
    )


def load_study(storage: str, study: str) -> optuna.Study:
    """Study `study` in the storage at URL `storage`, with the pruner the sweeper stored with it."""
    store = open_storage(storage)
    pruner = make_pruner(store.get_study_user_attrs(store.get_study_id_from_name(study)).get(PRUNER_ATTR))
    return optuna.load_study(study_name=study, storage=store, pruner=pruner)


def open_reporter(
    trial: Mapping[str, Any] | None, deferred: bool = False, studies: dict[tuple[str, str], optuna.Study] | None = None
) -> NullReporter:
    """The reporter for a job with config block `trial`: a TrialReporter inside a sweep, else a no-op.
    `studies` caches loaded studies by (storage, study) for a job that opens many reporters."""
    if trial is None or trial.get("id") is None:
        return NullReporter()
    key = (str(trial["storage"]), str(trial["study"]))
    studies = {} if studies is None else studies
    if key not in studies:
        studies[key] = load_study(*key)
    return TrialReporter(studies[key], int(trial["id"]), trial.get("report_every") or 1, deferred=deferred)


def _plain(value: Any) -> Any:
    """numpy scalars -> Python numbers so the storage can serialise them; NaN and inf as strings (JSON)."""
    if hasattr(value, "item") and callable(value.item):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value
