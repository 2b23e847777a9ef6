"""How many poses, and which: pose subsets (random, greedy farthest-first), the frames suggested for
labelling, and the comparison report over runs (docs/beyond_paper.md)."""

import numpy as np
import pandas as pd
import pytest

from retarget_lab import io
from retarget_lab.cli.app import save_run
from retarget_lab.cli.suggest_poses import main as suggest_main
from retarget_lab.data.poses import pose_features, select_poses
from retarget_lab.errors import RetargetError
from retarget_lab.evaluation.uncertainty import bootstrap_interval, frame_errors
from retarget_lab.experiments.options import check_config
from retarget_lab.experiments.run import labelled_splits, run_experiment
from retarget_lab.inference.suggest import suggest_poses, training_inputs
from retarget_lab.io.model_files import save_retargeter
from retarget_lab.reports.compare import compare


def _train(session):
    return session.labels[session.labels["split"] == "train"]


def test_random_subsets_are_seeded_draws_of_the_training_poses(embedded_session):
    a, b, c = (select_poses(embedded_session, 8, "random", seed) for seed in (0, 0, 1))
    assert len(_train(a)) == 8 and _train(a).equals(_train(b)) and not _train(a).equals(_train(c))
    full = _train(embedded_session)
    assert set(zip(_train(a)["take"], _train(a)["frame"])) <= set(zip(full["take"], full["frame"]))
    other = embedded_session.labels[embedded_session.labels["split"] != "train"].reset_index(drop=True)
    assert a.labels[a.labels["split"] != "train"].reset_index(drop=True).equals(other)  # val and test untouched
    assert select_poses(embedded_session, None) is embedded_session
    assert len(_train(select_poses(embedded_session, 40, "farthest"))) == len(full)  # n >= all: all of them
    assert a.meta["pose_selection"]["n"] == 8 and a.meta["pose_selection"]["of"] == len(full)


def test_farthest_first_is_greedy_in_marker_space(embedded_session):
    chosen = select_poses(embedded_session, 6, "farthest", 0).meta["pose_selection"]["frames"]
    frames, _, _ = embedded_session.complete_labelled("train")
    names = embedded_session.frame_names("train")
    X = pose_features(embedded_session, frames)
    idx = [names.index(n) for n in chosen]
    assert idx[0] == int(np.argmin(np.linalg.norm(X - X.mean(axis=0), axis=1)))  # seed 0: nearest the mean
    for k in range(1, len(idx)):  # each next pose is the farthest from all chosen before it
        nearest = np.min([np.linalg.norm(X - X[j], axis=1) for j in idx[:k]], axis=0)
        assert idx[k] == int(np.argmax(nearest))
    other = select_poses(embedded_session, 6, "farthest", 3).meta["pose_selection"]["frames"]
    assert other[0] != chosen[0]


def test_the_run_records_its_poses(embedded_session):
    session = select_poses(embedded_session, 12, "farthest")
    result = run_experiment(session, model={"name": "rbfn"})
    assert result.metrics["n_frames"]["train"] == 12 and result.metrics["poses"]["selection"] == "farthest"
    for bad, where in (({"n": 1}, "poses.n"), ({"selection": "best"}, "poses.selection"), ({"k": 1}, "poses.k")):
        with pytest.raises(RetargetError, match=rf"^{where}: "):
            check_config({"poses": {"n": None, "selection": "random", "seed": 0} | bad})


@pytest.fixture(scope="module")
def krr8(embedded_session):
    return run_experiment(select_poses(embedded_session, 8, "farthest"), model={"name": "krr"})


def test_suggestions_are_greedy_farthest_from_the_labelled_poses(krr8, embedded_session):
    rt = krr8.retargeter
    take = embedded_session.takes["facs"]
    table = suggest_poses(rt, {"facs": take}, embedded_session.rate, n=6, min_gap_s=0.5)
    assert list(table["rank"]) == list(range(1, 7)) and (np.diff(table["score"]) <= 1e-12).all()
    assert (np.abs(np.diff(np.sort(table["frame"]))) > 60).all()  # 0.5 s apart at 120 Hz
    # the first suggestion is the frame farthest (in region units) from every labelled pose
    encoded, labelled = rt.encode(take), training_inputs(rt)
    frame = int(table["frame"].iloc[0])
    from scipy.spatial.distance import cdist

    def unit(p):
        d = cdist(p, p)
        np.fill_diagonal(d, np.inf)
        return np.median(d.min(axis=1))

    score = max(cdist(encoded[r][frame : frame + 1], labelled[r]).min() / unit(labelled[r]) for r in labelled)
    assert table["score"].iloc[0] == pytest.approx(score, rel=1e-9)
    # a labelled pose itself is at distance 0 in every region: never suggested
    used = {int(f.split(":")[1]) for f in krr8.metrics["poses"]["frames"]}
    assert not used & set(table["frame"])


def test_suggest_cli(krr8, embedded_session, tmp_path, capsys):
    folder = save_retargeter(krr8.retargeter, tmp_path / "model", meta={"units": "mm"})
    io.write_c3d(tmp_path / "facs.c3d", list(embedded_session.marker_names), embedded_session.takes["facs"], 120.0)
    suggest_main([str(folder), str(tmp_path / "facs.c3d"), "--n", "3", "--out", str(tmp_path / "s.csv")])
    table = pd.read_csv(tmp_path / "s.csv")
    assert list(table.columns) == ["rank", "take", "frame", "time", "score", "region"] and len(table) == 3
    assert "facs" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:
        suggest_main([str(folder), str(tmp_path / "facs.c3d"), "--n", "0"])
    assert stop.value.code == 2 and "error: --n:" in capsys.readouterr().err


def test_the_comparison_report(embedded_session, krr8, tmp_path):
    krr16 = run_experiment(select_poses(embedded_session, 16, "farthest"), model={"name": "krr"})
    runs = {"rbfn": run_experiment(embedded_session, model={"name": "rbfn"}), "krr8": krr8, "krr16": krr16}
    for name, result in runs.items():
        config = {"model": {"name": result.metrics["model"]}, "curves_format": "csv"}
        config["data"] = {"_target_": "retarget_lab.data.embedded.make_session", "seed": 0}
        save_run(result, config, tmp_path / "runs" / name, embedded_session)
    written = compare([tmp_path / "runs"], tmp_path / "out", curves="jawOpen")
    assert {p.name for p in written} >= {"runs.csv", "compare.md", "every_frame.png", "mse_vs_poses.png", "curves.png"}
    table = pd.read_csv(tmp_path / "out" / "runs.csv").set_index("model")
    result = runs["rbfn"]
    test = labelled_splits(embedded_session)["test"]
    errors = frame_errors(result.retargeter.predict(test[0]), test[1], embedded_session.layout)["overall"]
    take, frame = zip(*(name.rsplit(":", 1) for name in test.names), strict=True)
    interval = bootstrap_interval(errors, take, [int(f) for f in frame])  # the frames' keys, as compare reads them
    row = table.loc["rbfn"]
    assert (row["test_lo"], row["test_hi"]) == pytest.approx(tuple(interval), rel=1e-6)
    assert row["test_ci_unit"] == interval.unit == "bootstrap over 9 independent frames of 6 takes"
    assert row["test_mse"] == pytest.approx(np.nanmean(errors), rel=1e-9)
    assert row["every_mse"] == pytest.approx(result.metrics["every_frame"]["mse"]["overall"])
    assert sorted(table.loc["krr", "poses"]) == [8, 16] and set(table.loc["krr", "selection"]) == {"farthest"}
    curves = pd.read_csv(tmp_path / "out" / "poses.csv")
    assert set(zip(curves["model"], curves["poses"])) == {("rbfn", 33), ("krr", 8), ("krr", 16)}
    text = (tmp_path / "out" / "compare.md").read_text()
    assert "| rbfn |" in text and "synthetic-0" in text
