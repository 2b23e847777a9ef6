"""`retarget-lab-preview` on curves retargeted from the embedded session."""

import numpy as np
import pytest
from helpers import run_cli
from matplotlib import image

from retarget_lab.experiments.run import run_experiment
from retarget_lab.inference.retarget import retarget_take, write_take


@pytest.fixture(scope="module")
def weights_csv(tmp_path_factory, embedded_session):
    rt = run_experiment(embedded_session, model={"name": "rbfn"}).retargeter
    take = embedded_session.takes["happy"][:240]
    result = retarget_take(rt, take, embedded_session.marker_names, embedded_session.rate, name="happy")
    return write_take(result, tmp_path_factory.mktemp("preview") / "happy.csv")[0]


@pytest.mark.slow
def test_frame_and_curves_are_non_blank_pngs(tmp_path, weights_csv):
    proc = run_cli(
        "retarget-lab-preview",
        str(weights_csv),
        "--frame",
        "100",
        "--out",
        str(tmp_path / "f.png"),
        "--curves",
        str(tmp_path / "c.png"),
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("f.png", "c.png"):
        png = tmp_path / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        pixels = image.imread(png)
        assert pixels.std() > 0.05 and len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 2
    assert image.imread(tmp_path / "f.png").shape[:2] == (450, 900)


def test_bad_frame_is_one_line_exit_2(tmp_path, weights_csv):
    proc = run_cli("retarget-lab-preview", str(weights_csv), "--frame", "99999", "--out", str(tmp_path / "f.png"))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: --frame: 99999 is out of range (0..239)"]
    assert not (tmp_path / "f.png").exists()
