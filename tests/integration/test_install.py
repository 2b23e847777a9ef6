"""An installed product: the wheel carries the configs, the sweep files and the packed rig data, and a user's own
config folder adds sweeps beside the shipped ones. (`.ci/run` installs the wheel into a fresh venv outside the
checkout and runs an experiment, a sweep and its report there.)"""

import json
import subprocess
import sys
import zipfile

import pytest
from helpers import ROOT, run_cli

from retarget_lab.cli.configs import CONF_DIR, sweeps_root


@pytest.mark.slow
def test_wheel_carries_configs_sweeps_and_assets(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    (wheel,) = tmp_path.glob("retarget_lab-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"retarget_lab/conf/{p.relative_to(ROOT / 'conf').as_posix()}" for p in (ROOT / "conf").rglob("*.yaml")}
    shipped |= {
        f"retarget_lab/conf/sweeps/{p.relative_to(ROOT / 'sweeps').as_posix()}"
        for p in (ROOT / "sweeps").rglob("*.yaml")
    }
    shipped |= {
        f"retarget_lab/assets/{n}"
        for n in ("ict_facekit.npz", "alex_rom_3.npz", "LICENSE.ict-facekit", "LICENSE.livelinkface", "README.md")
    }
    shipped |= {"retarget_lab/conf/__init__.py", "hydra_plugins/retarget_lab_sweeper/config.py"}
    assert shipped <= names, sorted(shipped - names)
    assert not [n for n in names if n.endswith((".obj", ".csv"))]  # no raw third-party files


def test_configs_are_found_through_the_package():
    assert (sweeps_root() / "sweeps" / "ann_search.yaml").is_file()
    assert (ROOT / "conf").samefile(CONF_DIR)  # the editable install reads the checkout's folders themselves


@pytest.mark.slow
def test_a_user_config_dir_adds_a_sweep(tmp_path):
    (tmp_path / "mine" / "sweeps").mkdir(parents=True)
    sweep = "# @package _global_\n# Linear RBF.\nmodel:\n  kernel: linear\n"
    (tmp_path / "mine" / "sweeps" / "linear.yaml").write_text(sweep)
    done = run_cli("retarget-lab", "--config-dir", "mine", "+sweeps=linear", "hydra.run.dir=run", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((tmp_path / "run" / "config.json").read_text())["model"]["kernel"] == "linear"
    done = run_cli("retarget-lab", "--config-dir", "mine", "+sweeps=rbf_kernels", "--cfg", "hydra", cwd=tmp_path)
    assert done.returncode == 0 and "study_name: rbf_kernels" in done.stdout  # the shipped sweeps are still there
