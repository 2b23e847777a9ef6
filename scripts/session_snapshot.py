"""Every array of the embedded and rig sessions (default and non-default knobs) in one npz, to prove a refactor
of the data generators changed nothing, bit for bit.

    python scripts/session_snapshot.py save before.npz      # on the old code
    python scripts/session_snapshot.py compare before.npz   # on the new code: exit 1 on any difference

Each session contributes its names, rate and units (JSON), every take, the labels (numbers and the take / split
columns), every array and JSON value of its meta (but the generation time), and its `session_fingerprint`. The
knob checks contribute the one-line message of each bad knob, and conf/data/*.yaml their `data_fingerprint`.
The shared raw data (a Live Link Face CSV, the OBJ rig folder) is used where it exists (../shared/data).
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from retarget_lab.data.embedded import make_session
from retarget_lab.data.rig_session import load_rig_session
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.provenance import data_fingerprint, session_fingerprint

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
CSV = SHARED / "livelinkface" / "alex_rom_3.csv"

EMBEDDED = {
    "embedded_default": {},
    "embedded_seed3": {"seed": 3},
    "embedded_knobs": {
        "seed": 5,
        "n_poses": 40,
        "noise_mm": 0.5,
        "head_rotation_deg": 8.0,
        "head_translation_mm": 5.0,
        "gap_rate": 3.0,
        "max_gap_frames": 6,
        "label_noise": 0.1,
        "n_val_frames": 4,
        "n_test_frames": 12,
        "rate": 90.0,
        "identity_jitter": 0.08,
    },
    "embedded_still": {"seed": 1, "noise_mm": 0, "head_rotation_deg": 0, "head_translation_mm": 0, "gap_rate": 0},
}
RIG = {
    "rig_facs": {"rig": "ict", "curves": "alex_rom_3", "seed": 2, "train_poses": "facs"},
    "rig_procedural_peaks": {
        "rig": "procedural",
        "curves": "alex_rom_3",
        "seed": 4,
        "train_poses": "peaks",
        "rate": 60.0,
        "noise_mm": 0.5,
        "gap_rate": 2.0,
        "max_gap_frames": 8,
        "label_noise": 0.05,
        "head_rotation_deg": 10.0,
        "expressiveness": 0.4,
    },
}
if CSV.is_file():  # through the Live Link Face reader, not the packed take
    RIG["rig_csv"] = {"rig": "procedural", "curves": str(CSV), "seed": 1, "n_train": 20}
BAD = [  # (factory, knobs) that must fail with a one-line message
    ("embedded", {"seed": -1}),
    ("embedded", {"n_poses": 1}),
    ("embedded", {"n_val_frames": 61}),
    ("embedded", {"max_gap_frames": 0}),
    ("embedded", {"noise_mm": -0.1}),
    ("embedded", {"gap_rate": float("nan")}),
    ("embedded", {"head_rotation_deg": 50}),
    ("embedded", {"label_noise": 0.6}),
    ("embedded", {"identity_jitter": 0.3}),
    ("embedded", {"rate": 10}),
    ("embedded", {"seed": True}),
    ("rig", {"train_poses": "random"}),
    ("rig", {"rate": 3000}),
    ("rig", {"n_train": 1}),
    ("rig", {"n_rigid": 2}),
    ("rig", {"expressiveness": 1.0}),
    ("rig", {"block_seconds": 0}),
    ("rig", {"noise_mm": -1}),
    ("rig", {"gap_rate": -1}),
]


def factory(target: str):
    module, _, name = target.rpartition(".")
    return getattr(importlib.import_module(module), name)


def conf(name: str) -> dict:
    return yaml.safe_load((ROOT / "conf" / "data" / f"{name}.yaml").read_text())


def session_arrays(prefix: str, session) -> dict[str, np.ndarray]:
    head = [
        session.marker_names,
        session.rigid_markers,
        session.marker_regions,
        session.shape_names,
        session.shape_regions,
        session.rate,
        session.units,
        session.name,
    ]
    out = {f"{prefix}/head": np.array(json.dumps(head, sort_keys=True))}
    out |= {f"{prefix}/takes/{k}": v for k, v in session.takes.items()}
    labels = session.labels
    out[f"{prefix}/labels/values"] = labels[session.shape_names].to_numpy()
    for column in ("take", "frame", "split"):
        out[f"{prefix}/labels/{column}"] = labels[column].to_numpy().astype(str if column != "frame" else int)
    out[f"{prefix}/labels/columns"] = np.array(list(labels.columns))
    plain = {}
    for key, value in session.meta.items():
        if key == "seconds":
            continue
        if isinstance(value, dict) and value and all(isinstance(v, np.ndarray) for v in value.values()):
            out |= {f"{prefix}/meta/{key}/{k}": v for k, v in value.items()}
        else:
            plain[key] = value
    out[f"{prefix}/meta/plain"] = np.array(json.dumps(plain, sort_keys=True, default=str))
    out[f"{prefix}/sha256"] = np.array(session_fingerprint(session))
    return out


def snapshot() -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for name in ("embedded", "rig"):  # the configs' own factories, as the app instantiates them
        data = conf(name)
        knobs = {k: v for k, v in data.items() if k != "_target_"}
        arrays |= session_arrays(f"conf_{name}", factory(data["_target_"])(**knobs))
        arrays[f"conf_{name}/data_fingerprint"] = np.array(data_fingerprint(data))
    for name, knobs in EMBEDDED.items():
        arrays |= session_arrays(name, make_session(**knobs))
    for name, knobs in RIG.items():
        arrays |= session_arrays(name, load_rig_session(**knobs))
    messages = []
    for which, knobs in BAD:
        try:
            make_session(**knobs) if which == "embedded" else load_rig_session("procedural", "alex_rom_3", **knobs)
            messages.append(f"{which} {knobs}: no error")
        except RetargetError as err:
            messages.append(f"{which} {knobs}: {err}")
    arrays["bad_knobs"] = np.array(messages)
    return arrays


def compare(path: Path) -> int:
    now = snapshot()
    with np.load(path, allow_pickle=False) as saved:
        before = {k: saved[k] for k in saved.files}
    problems = [f"only before: {k}" for k in sorted(before.keys() - now.keys())]
    problems += [f"only now: {k}" for k in sorted(now.keys() - before.keys())]
    for key in sorted(before.keys() & now.keys()):
        a, b = before[key], now[key]
        nan = a.dtype.kind == "f" and b.dtype.kind == "f"
        if a.dtype != b.dtype or not np.array_equal(a, b, equal_nan=nan):
            problems.append(f"differs: {key}")
    for line in problems:
        print(line)
    print(f"{len(before)} arrays compared with np.array_equal: {len(problems)} differences")
    return 1 if problems else 0


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("save", "compare"):
        print(__doc__)
        return 2
    if argv[0] == "save":
        arrays = snapshot()
        np.savez_compressed(argv[1], **arrays)
        print(f"saved {len(arrays)} arrays to {argv[1]}")
        return 0
    return compare(Path(argv[1]))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
