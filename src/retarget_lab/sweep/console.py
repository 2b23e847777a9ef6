"""What a sweep prints: one live progress display, not every job's log.

`hydra.sweeper.console`:
- `progress` (default): on a terminal one tqdm bar, redrawn in place; otherwise (CI, `| tee`, a file) one plain
  line every `hydra.sweeper.progress_every` seconds. Jobs log to their own log file only (their console
  handler is set to WARNING), and Hydra's launcher lines are dropped.
- `quiet`: the start line, trial failures and the final line.
- `verbose` (or `hydra.verbose=true`): as before this display existed: each job's log (tables) on the console,
  the launcher's lines, a progress line after every batch.

Either way the launcher lines never hold a population batch's JSON, only how many trials it carries, and the
final line is printed. The display reads the study from the storage in a background thread, so it moves while
a long job runs; how often adapts to what a read costs (at most ~5 % of the time is spent reading).
"""

from __future__ import annotations

import logging
import re
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, TextIO

from optuna.trial import FrozenTrial, TrialState
from tqdm import tqdm

from retarget_lab.errors import few
from retarget_lab.sweep.ledger import DISCARDED, counts

MODES = ("progress", "quiet", "verbose")
WARNINGS_ATTR = "warnings"  # the trial attr app.frame_error_attrs writes
REGION_PARAM = "region"  # a study whose trials differ in this param shows the best trial of each value
STEPS_ATTR = "steps_total"  # trial user attr: the steps a job will report in all (population jobs write it)
BAR_POLL_S = 1.0  # the shortest time between two reads of the study for the bar
READ_SHARE = 0.05  # at most this share of the time is spent reading the study
# The share of a trial its reported steps stand for: the rest is its evaluation, its folder and its tell, which a
# population job does after the last epoch. Counting all steps as the whole trial, the time left sat at 0 then.
STEP_SHARE = 0.9
_REGION_IN_TEXT = re.compile(r"[{,]\s*region\s*:\s*['\"]?([A-Za-z_][\w-]*)")
_BATCH = re.compile(r"(\S*\.batch=)'(?:[^'\\]|\\.)*'")


@dataclass(frozen=True)
class Stats:
    done: int  # trials that count (COMPLETE, PRUNED, FAIL not discarded)
    running: int
    failed: int
    pruned: int
    progress: float  # done + the reported share of the running trials that know their total steps
    best: str  # "0.00783 (#3)" or "upper 0.012 (#5), eyes ...", "-" before any complete trial
    warned: int = 0  # complete trials whose run warned (their user attr `warnings`; the texts: job logs)


def stats(trials: Sequence[FrozenTrial], maximize: bool = False, directions: Sequence[str] | None = None) -> Stats:
    running = [t for t in trials if t.state == TrialState.RUNNING]
    done = sum(map(counts, trials))
    share = 0.0
    for trial in running:
        total = trial.user_attrs.get(STEPS_ATTR)
        if isinstance(total, (int, float)) and total > 0 and trial.intermediate_values:
            share += STEP_SHARE * min(max(trial.intermediate_values) / total, 1.0)
    return Stats(
        done=done,
        running=len(running),
        failed=sum(t.state == TrialState.FAIL and DISCARDED not in t.user_attrs for t in trials),
        pruned=sum(t.state == TrialState.PRUNED for t in trials),
        progress=done + share,
        best=pareto_text(trials, directions) if directions else best_text(trials, maximize),
        warned=warned(trials),
    )


def warned(trials: Sequence[FrozenTrial]) -> int:
    """How many complete trials stored warnings (shape parameter on its grid's edge, epoch minimum at the last
    epoch): one count on the display rather than one console line per trial."""
    return sum(t.state == TrialState.COMPLETE and bool(t.user_attrs.get(WARNINGS_ATTR)) for t in trials)


def best_text(trials: Sequence[FrozenTrial], maximize: bool = False) -> str:
    """The best COMPLETE trial, or the best of each region when the trials differ in their `region` param."""
    complete = [t for t in trials if t.state == TrialState.COMPLETE and t.value is not None]
    if not complete:
        return "-"
    groups: dict[Any, list[FrozenTrial]] = {}
    for trial in complete:
        groups.setdefault(trial_region(trial), []).append(trial)

    def best(group: list[FrozenTrial]) -> str:
        trial = (max if maximize else min)(group, key=lambda t: t.value)
        return f"{trial.value:.4g} (#{trial.number})"

    if len(groups) == 1:
        return best(complete)
    return ", ".join(f"{region} {best(group)}" for region, group in groups.items())


def pareto_front(trials: Sequence[FrozenTrial], directions: Sequence[str]) -> list[FrozenTrial]:
    """The COMPLETE trials no other COMPLETE trial dominates (as good in every objective, better in one)."""
    signs = [1.0 if d == "minimize" else -1.0 for d in directions]
    points = [
        (t, [s * v for s, v in zip(signs, t.values, strict=True)])
        for t in trials
        if t.state == TrialState.COMPLETE and t.values is not None and len(t.values) == len(signs)
    ]

    def dominated(p: list[float]) -> bool:
        return any(all(a <= b for a, b in zip(q, p)) and q != p for _, q in points)

    return [t for t, p in points if not dominated(p)]


def pareto_text(trials: Sequence[FrozenTrial], directions: Sequence[str]) -> str:
    """'Pareto front 3 (#2, #5, #7)' of a multi-objective study, '-' before any complete trial."""
    front = pareto_front(trials, directions)
    if not front:
        return "-"
    numbers = [f"#{t.number}" for t in front]
    return f"Pareto front {len(front)} ({few(numbers)})"


def trial_region(trial: FrozenTrial) -> str | None:
    """The region a trial trains: its `region` param, or the `region:` of a swept dict such as ann_search's
    `network={region: upper, hidden: [20,10]}` (Optuna stores a dict choice as its override text)."""
    if trial.params.get(REGION_PARAM) is not None:
        return str(trial.params[REGION_PARAM])
    for value in trial.params.values():
        found = _REGION_IN_TEXT.search(value) if isinstance(value, str) else None
        if found:
            return found.group(1)
    return None


def line(s: Stats, total: int, elapsed: float, eta: float | None) -> str:
    left = "?" if eta is None else f"~{clock(eta)}"
    return (
        f"trials {s.done}/{total} done, {s.running} running, {s.failed} failed, {s.pruned} pruned | "
        f"best {s.best} | {clock(elapsed)} elapsed, {left} left"
    ) + (f" | {s.warned} with warnings (their metrics.json, job logs; retarget-lab-report)" if s.warned else "")


def final_line(s: Stats, total: int, elapsed: float, tail: str = "") -> str:
    """The sweep's last line: the count, the best, the time it took, then `tail` (what is missing, where the
    sweep is, what to run next)."""
    warnings = f" | {s.warned} with warnings (their metrics.json, job logs)" if s.warned else ""
    return (
        f"trials {s.done}/{total} done, {s.running} running, {s.failed} failed, {s.pruned} pruned | "
        f"best {s.best} | {clock(elapsed)} elapsed{warnings}{tail}"
    )


def clock(seconds: float) -> str:
    return str(timedelta(seconds=round(seconds)))


def shorten_batches(text: str) -> str:
    """A launcher line with each `<key>.batch='[JSON]'` override replaced by the number of trials it holds."""
    return _BATCH.sub(lambda m: f"{m.group(1)}<{m.group(0).count('number')} trials>", text)


class _ShortBatches(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str) and ".batch=" in record.msg:
            record.msg = shorten_batches(record.msg)
        return True


_FILTER = _ShortBatches()


class Console:
    """The sweep's console: `start`, `update` (after each batch), `say` (a line above the display), `close`."""

    def __init__(
        self,
        read: Callable[[], Sequence[FrozenTrial]],
        total: int,
        mode: str = "progress",
        every: float = 30.0,
        maximize: bool = False,
        stream: TextIO | None = None,
        directions: Sequence[str] | None = None,
    ) -> None:
        self.read, self.total, self.mode, self.every, self.maximize = read, total, mode, every, maximize
        self.directions = directions  # several: a multi-objective study, whose best is its Pareto front
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bar: tqdm | None = None
        self._start = time.monotonic()
        self._start_progress = 0.0
        self._last_line = 0.0
        self._end: float | None = None  # the estimated end (monotonic), counted down between estimates
        self._estimated_at = -1.0  # the progress it was estimated at

    # ---- the launcher and the jobs

    def quiet_loggers(self, launcher: object) -> None:
        """Before each launch (jobs reconfigure logging): shorten batch overrides in the launcher's lines, and
        drop those lines unless verbose."""
        names = {"hydra._internal.core_plugins.basic_launcher", type(launcher).__module__}
        names.add(type(launcher).__module__.rpartition(".")[0])  # e.g. hydra_plugins.hydra_joblib_launcher
        for name in filter(None, names):
            logger = logging.getLogger(name)
            if _FILTER not in logger.filters:
                logger.addFilter(_FILTER)
            if self.mode != "verbose":
                logger.setLevel(logging.WARNING)

    # ---- the display

    def start(self, trials: Sequence[FrozenTrial]) -> None:
        self._start = time.monotonic()
        self._start_progress = stats(trials, self.maximize, self.directions).progress
        self._last_line = self._start
        if self.mode != "progress":
            return
        if self.tty:
            self._bar = tqdm(
                total=self.total,
                initial=self._start_progress,
                file=self.stream,
                bar_format="{bar:20} {desc}",
                dynamic_ncols=True,
                leave=False,  # cleared at the end: the final line replaces it (not a second copy above it)
            )
        self._thread = threading.Thread(target=self._poll, name="sweep-progress", daemon=True)
        self._thread.start()
        self.update(trials)

    def update(self, trials: Sequence[FrozenTrial] | None = None) -> None:
        """Redraw (the bar), or print a line when due (no terminal) or always (verbose)."""
        if trials is None:
            trials = self.read()
        s = stats(trials, self.maximize, self.directions)
        if s.done >= self.total:
            return  # the final line says it, once (not a last redraw or line with the same count above it)
        now = time.monotonic()
        text = line(s, self.total, now - self._start, self._eta(s, now))
        with self._lock:
            if self._bar is not None:
                self._bar.n = min(s.progress, self.total)
                self._bar.set_description_str(text, refresh=False)
                self._bar.refresh()
            elif self.mode == "verbose" or (self.mode == "progress" and now - self._last_line >= self.every):
                print(text, file=self.stream, flush=True)
                self._last_line = now

    def say(self, message: str) -> None:
        with self._lock:
            if self._bar is not None:
                self._bar.clear()
                print(message, file=self.stream, flush=True)
                self._bar.refresh()
            elif self.mode != "quiet" or message.startswith("error"):
                print(message, file=self.stream, flush=True)

    def close(self, final: bool = True, note: str = "", lines: Sequence[str] = ()) -> None:
        """Stop the display; print `lines`, then the final line, ending with `note` (neither after an error: that
        is the last line)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None
        if final:
            s = stats(self.read(), self.maximize, self.directions)
            for text in lines:
                print(text, file=self.stream, flush=True)
            print(final_line(s, self.total, time.monotonic() - self._start, note), file=self.stream, flush=True)

    def _eta(self, s: Stats, now: float) -> float | None:
        """The time left, counted down between the moments the progress moves. Re-estimated from the rate so far
        when the progress moved, or when the countdown ran out without the sweep ending (the rate was lower):
        without that, it rose while no trial ended and sat at 0 while the last ones were written."""
        made = s.progress - self._start_progress
        if s.done >= self.total:
            return 0.0
        if made <= 0:
            return None
        if s.progress != self._estimated_at or self._end is None or self._end <= now + 0.5:
            rate = made / (now - self._start)
            self._end, self._estimated_at = now + (self.total - s.progress) / rate, s.progress
        return self._end - now

    def _poll(self) -> None:
        wait = BAR_POLL_S if self.tty else min(self.every, BAR_POLL_S * 5)
        while not self._stop.wait(wait):
            began = time.monotonic()
            try:
                self.update()
            except Exception:  # a storage hiccup: the display waits for the next read
                pass
            cost = time.monotonic() - began
            base = BAR_POLL_S if self.tty else min(self.every, BAR_POLL_S * 5)
            wait = max(base, cost / READ_SHARE)
