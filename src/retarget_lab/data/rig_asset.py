"""The real-rig benchmark, packed inside the package: the ICT-FaceKit cut and the Live Link Face take.

Both are MIT-licensed third-party data (notices and provenance in `retarget_lab/assets/`). They ship as two
compressed npz files, so `data=rig`, `retarget-lab-preview --rig ict` and the rig tests work on any install:
- `ict_facekit.npz` (rig "ict"): the neutral mesh, 53 expression shapes and 5 identity modes of the
  11248-vertex cut, as integers in units of 1e-5 cm. The OBJ files print 5 decimals, so the integers are the
  files' numbers exactly (`pack_rig` checks this), and shapes are stored as integer deltas from the neutral,
  which are mostly zero and compress well. Quads, landmarks and rigid vertices as in `load_obj_rig`.
- `alex_rom_3.npz` (take "alex_rom_3"): the times and the clamped weights that `read_livelinkface` reads from
  the CSV, as float64 (bit-identical to reading the CSV).

`python -m retarget_lab.data.rig_asset SHARED_DATA_DIR` regenerates both from the raw files (`ict-facekit/` and
`livelinkface/alex_rom_3.csv` under SHARED_DATA_DIR); the raw files are never part of the repository.
"""

from __future__ import annotations

import argparse
import io
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from retarget_lab.data.rig import NEUTRAL, BlendshapeRig, load_obj_rig
from retarget_lab.errors import RetargetError
from retarget_lab.io.live_link import read_livelinkface
from retarget_lab.io.obj import read_obj

ASSETS = "retarget_lab.assets"
RIG_FILE = "ict_facekit.npz"
TAKE_FILE = "alex_rom_3.npz"
PACKED_RIGS = ("ict",)  # names `load_rig_session(rig=...)` and `--rig` accept besides folders and "procedural"
PACKED_TAKES = ("alex_rom_3",)  # names `load_rig_session(curves=...)` accepts besides CSV paths
QUANTUM = 1e5  # integers per cm: the OBJ files' 5 decimals


def asset_path(name: str) -> Path:
    """The path of one packed file inside the installed package."""
    return Path(str(resources.files(ASSETS).joinpath(name)))


# ------------------------------------------------------------------------------------------- loading
def load_packed_rig(name: str = "ict") -> BlendshapeRig:
    """The packed ICT-FaceKit rig, equal to `load_obj_rig` of the OBJ folder (positions to ~1e-15 cm)."""
    if name not in PACKED_RIGS:
        raise RetargetError("data.rig", f"no packed rig {name!r} (packed: {', '.join(PACKED_RIGS)})")
    with np.load(asset_path(RIG_FILE)) as z:
        neutral_q = z["neutral"].astype(np.int64)
        neutral = neutral_q / QUANTUM
        # positions exactly as the OBJ files print them; deltas as load_obj_rig computes them (shape - neutral)
        deltas = ((neutral_q + z["deltas"]) / QUANTUM) - neutral
        identities = ((neutral_q + z["identities"]) / QUANTUM) - neutral
        sizes, flat = z["face_sizes"], z["face_indices"]
        info = json.loads(str(z["meta"]))
    faces = [tuple(int(i) for i in f) for f in np.split(flat, np.cumsum(sizes)[:-1])]
    meta = {"folder": f"packed:{RIG_FILE}", "identity_files": info["identity_files"]}
    meta |= {k: info[k] for k in ("landmarks", "rigid_vertices") if k in info}
    return BlendshapeRig(
        neutral, deltas, info["shape_names"], faces, identities, units="cm", name=info["name"], meta=meta
    )


def load_packed_take(name: str = "alex_rom_3") -> tuple[np.ndarray, pd.DataFrame]:
    """The packed Live Link Face take as `read_livelinkface` returns it: times (T,) in s, weights (T, B)."""
    if name not in PACKED_TAKES:
        raise RetargetError("data.curves", f"no packed take {name!r} (packed: {', '.join(PACKED_TAKES)})")
    with np.load(asset_path(TAKE_FILE)) as z:
        return z["times"].copy(), pd.DataFrame(z["weights"], columns=[str(c) for c in z["shape_names"]])


# ------------------------------------------------------------------------------------------- packing
def _quantise(values: np.ndarray, where: Path) -> np.ndarray:
    q = np.round(values * QUANTUM)
    if not np.array_equal(q / QUANTUM, values):
        raise RetargetError(str(where), f"positions are not multiples of {1 / QUANTUM:g}: cannot pack exactly")
    return q.astype(np.int64)


def pack_rig(folder: Path, out: Path) -> None:
    """Write the rig npz from an ICT-FaceKit OBJ folder (the 11248-vertex cut)."""
    folder = Path(folder)
    rig = load_obj_rig(folder)  # validates the folder, gives shape list, faces, landmarks, identity files
    neutral = _quantise(read_obj(folder / NEUTRAL)[0], folder / NEUTRAL)

    def offsets(files: list[str]) -> np.ndarray:
        return np.stack([_quantise(read_obj(folder / f)[0], folder / f) - neutral for f in files]).astype(np.int32)

    info = {"name": rig.name, "shape_names": rig.shape_names, "identity_files": rig.meta["identity_files"]}
    info |= {k: rig.meta[k] for k in ("landmarks", "rigid_vertices") if k in rig.meta}
    arrays = {
        "neutral": neutral.astype(np.int32),
        "deltas": offsets([f"{s}.obj" for s in rig.shape_names]),
        "identities": offsets(rig.meta["identity_files"]),
        "face_sizes": np.array([len(f) for f in rig.faces], dtype=np.uint8),
        "face_indices": np.concatenate([np.array(f, dtype=np.int32) for f in rig.faces]),
        "meta": np.array(json.dumps(info)),
    }
    _save(out, arrays)


def pack_take(csv: Path, out: Path) -> None:
    """Write the take npz from a Live Link Face CSV."""
    times, weights = read_livelinkface(csv)
    arrays = {"times": times, "weights": weights.to_numpy(float), "shape_names": np.array(list(weights.columns))}
    _save(out, arrays)


def _save(out: Path, arrays: dict) -> None:
    """Written whole, so an interruption leaves no truncated asset. np.savez stamps every member 1980-01-01,
    so re-packing the same files gives the same bytes."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    Path(out).write_bytes(buffer.getvalue())


def sha256(path: Path) -> str:
    from retarget_lab.io.safefile import file_sha256

    return file_sha256(Path(path)).hex()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m retarget_lab.data.rig_asset", description=__doc__.split("\n")[0])
    p.add_argument("shared_data", type=Path, help="folder with ict-facekit/ and livelinkface/alex_rom_3.csv")
    p.add_argument("--out", type=Path, default=asset_path(""), help="asset folder (default: the package's)")
    args = p.parse_args(argv)
    pack_rig(args.shared_data / "ict-facekit", args.out / RIG_FILE)
    pack_take(args.shared_data / "livelinkface" / "alex_rom_3.csv", args.out / TAKE_FILE)
    for name in (RIG_FILE, TAKE_FILE):
        path = args.out / name
        print(f"{path}: {path.stat().st_size / 1e6:.2f} MB, sha256 {sha256(path)}")


if __name__ == "__main__":
    main()
