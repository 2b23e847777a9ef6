"""Headless previews: PNG frames, GIF animations and weight-curve plots."""

import numpy as np
import pytest
from matplotlib import animation
from matplotlib.image import imread

from retarget_lab.data.rig import procedural_face_rig
from retarget_lab.data.rig_asset import load_packed_rig
from retarget_lab.errors import RetargetError
from retarget_lab.inference.preview import plot_weight_curves, render_animation, render_frame
from retarget_lab.pipeline.shapes import ARKIT_SHAPES


def _weights(**active):
    w = np.zeros(len(ARKIT_SHAPES))
    for name, value in active.items():
        w[ARKIT_SHAPES.index(name)] = value
    return w


def _assert_picture(path, size):
    image = imread(path)[..., :3]
    assert image.shape[:2] == (size[1], size[0])
    assert image.std() > 0.05
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 2


def test_procedural_frame(tmp_path):
    rig = procedural_face_rig(ARKIT_SHAPES)
    path = render_frame(
        rig,
        _weights(jawOpen=0.8, mouthSmileLeft=1.0),
        _weights(jawOpen=0.5),
        path=tmp_path / "f.png",
        size=(640, 360),
        title="procedural",
    )
    _assert_picture(path, (640, 360))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_frame_beside_markers(tmp_path):
    rig = procedural_face_rig(ARKIT_SHAPES)
    markers = rig.neutral[::20] * 10 + [0, 1600, 0]
    path = render_frame(
        rig,
        _weights(eyeBlinkLeft=1.0),
        markers=markers,
        marker_regions=["lower"] * len(markers),
        path=tmp_path / "m.png",
        size=(500, 300),
    )
    _assert_picture(path, (500, 300))


def test_ict_frame(tmp_path):
    rig = load_packed_rig()
    pred = _weights(jawOpen=0.6, browInnerUp=1.0, eyeBlinkRight=1.0)
    path = render_frame(rig, pred, np.zeros(51), shape_names=ARKIT_SHAPES, path=tmp_path / "ict.png", size=(800, 400))
    _assert_picture(path, (800, 400))


@pytest.mark.skipif(not animation.writers.is_available("pillow"), reason="Pillow is not installed")
def test_gif(tmp_path):
    rig = procedural_face_rig(ARKIT_SHAPES)
    t = np.linspace(0, 1, 6)[:, None]
    pred = t * _weights(jawOpen=1.0, eyeBlinkLeft=1.0)
    path = render_animation(rig, pred, 0.8 * pred, path=tmp_path / "a.gif", fps=10, size=(320, 200))
    assert path.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    from PIL import Image

    with Image.open(path) as gif:
        assert gif.size == (320, 200) and gif.n_frames == 6


def test_animation_format_errors(tmp_path):
    rig = procedural_face_rig(ARKIT_SHAPES)
    with pytest.raises(RetargetError, match="unknown animation format"):
        render_animation(rig, np.zeros((2, 51)), path=tmp_path / "a.avi")
    with pytest.raises(RetargetError, match="2 predicted frames but 3 ground-truth frames"):
        render_animation(rig, np.zeros((2, 51)), np.zeros((3, 51)), path=tmp_path / "a.gif")


@pytest.mark.slow
def test_weight_curves(tmp_path):
    import pandas as pd

    times = np.arange(240) / 120
    truth = pd.DataFrame(np.clip(np.sin(np.outer(times, np.arange(1, 52))), 0, 1), columns=ARKIT_SHAPES)
    path = plot_weight_curves(times, truth * 0.9, truth=truth, path=tmp_path / "c.png", size=(900, 600))
    _assert_picture(path, (900, 600))
    path = plot_weight_curves(times, truth.to_numpy(), ARKIT_SHAPES, shapes=["jawOpen"], path=tmp_path / "one.png")
    assert path.is_file()
    with pytest.raises(RetargetError, match="unknown blendshapes: nope"):
        plot_weight_curves(times, truth, shapes=["nope"], path=tmp_path / "x.png")
