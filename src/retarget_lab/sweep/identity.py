"""A sweep's identity: the fingerprint of the settings its trials share, stored with its study.

A sweep dir and study name are fixed by the sweep file, so re-running a command resumes. That must not hold
for another experiment: `data.seed=1` after a seed-0 sweep would top up (or silently reuse) the seed-0 study.
So the sweeper stores, in the study, the resolved job config without

- the swept params (each trial sets its own: the study holds them),
- `hydra` (Hydra's output, logging and sweeper settings: where results go, not what they are),
- what the sweeper fills per job (`<trial_key>.storage/study/id/batch`) and `<trial_key>.workers` (threads that
  give the same results),

as flat `key: value` pairs, and their sha256 (`fingerprint`). A re-run whose pairs differ stops with exit 2 and
names the keys, unless `hydra.sweeper.resume=force` (then the new pairs are stored). No Hydra here.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from typing import Any

FINGERPRINT_ATTR = "fingerprint"  # study user attr: sha256 of the identity (16 hex digits)
IDENTITY_ATTR = "config"  # study user attr: the identity itself, {dotted key: value}
PER_JOB = ("storage", "study", "id", "batch", "workers")  # trial-block keys that do not change a result
SHOWN = 3  # differing keys named in full in the error message


def identity(config: Mapping[str, Any], swept: Iterable[str], trial_key: str) -> dict[str, Any]:
    """The flat {dotted key: value} of a resolved job `config` (hydra node included or not) that every trial of
    the sweep shares: without `hydra`, the `swept` keys (and what lies below them) and the per-job keys."""
    flat = _flatten({k: v for k, v in config.items() if k != "hydra"})
    dropped = [*swept, *(f"{trial_key}.{k}" for k in PER_JOB)]
    return {k: v for k, v in flat.items() if not any(k == d or k.startswith(d + ".") for d in dropped)}


def fingerprint(ident: Mapping[str, Any]) -> str:
    text = json.dumps(ident, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def differences(stored: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """`key stored -> now` for every key whose value differs (`(absent)` where a side lacks it), sorted."""
    absent = object()
    out = []
    for key in sorted(set(stored) | set(now)):
        a, b = stored.get(key, absent), now.get(key, absent)
        if _json(a) != _json(b):
            out.append(f"{key} {_show(a, absent)} -> {_show(b, absent)}")
    return out


def summary(diffs: list[str]) -> str:
    """The first SHOWN differences, and how many more."""
    text = ", ".join(diffs[:SHOWN])
    return text + (f" and {len(diffs) - SHOWN} more" if len(diffs) > SHOWN else "")


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, Mapping) and node:
        out: dict[str, Any] = {}
        for key, value in node.items():
            out |= _flatten(value, f"{prefix}{key}.")
        return out
    return {prefix[:-1]: node}


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _show(value: Any, absent: object) -> str:
    if value is absent:
        return "(absent)"
    text = _json(value)
    return text if len(text) <= 40 else text[:37] + "..."
