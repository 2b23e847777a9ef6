"""Every verdict rule of the reproduction report on constructed numbers: one case that holds, one that partly
holds and one that does not, and the paper's own numbers where the paper gives them (a rule its own figures
fail reads the sentence wrongly)."""

from __future__ import annotations

import pytest

from retarget_lab.reproduction import rules as R
from retarget_lab.reproduction.rules import HOLDS, NOT, PARTLY

U, E, L = "upper", "eyes", "lower"


def reg(u, e, lo):
    return {U: u, E: e, L: lo}


COMBOS = ("sigmoid [0,1]", "tanh [-1,1]", "sigmoid [-1,1]", "tanh [0,1]")

CASES = [
    # rule, args of the holds case, args of the partly case, args of the does-not-hold case
    (R.rule_p1_interpolates, ({U: 1e-31, E: 1e-30, "face": 2e-31},), ({U: 1e-31, E: 1e-3},), ({U: 0.01},)),
    (R.rule_p2_regions_better, (0.03, 0.045, 0.02, 0.05), (0.03, 0.045, 0.06, 0.05), (0.05, 0.045, 0.06, 0.05)),
    (
        R.rule_p3_shape_zero,
        ({U: 0.0, E: 0.0, L: 0.0, "face": 0.0},),
        ({U: 0.0, E: 0.3, L: 0.0},),
        ({U: 0.1, E: 0.3, L: 0.02},),
    ),
    (R.rule_p4_ann_train, (0.01, 0.012), (0.01, 0.05), (0.5, 0.0001)),
    (
        R.rule_p5_ann_close_to_rbfn,
        (reg(0.05, 0.04, 0.02), reg(1200, 1000, 1500), R.PAPER_RBFN_TEST),
        (reg(0.05, 0.4, 0.02), reg(1200, 1000, 4000), R.PAPER_RBFN_TEST),
        (reg(0.5, 0.4, 0.2), reg(1200, 1000, 1500), R.PAPER_RBFN_TEST),
    ),
    (
        R.rule_p6_rises,
        (reg(1000, 1200, 1500), reg(0.04, 0.03, 0.01), reg(0.05, 0.04, 0.02)),
        (reg(1000, 5000, 1500), reg(0.04, 0.03, 0.01), reg(0.05, 0.03, 0.02)),
        (reg(5000, 5000, 100), reg(0.04, 0.03, 0.01), reg(0.04, 0.03, 0.02)),
    ),
    (
        R.rule_p7_rbfn_raw,
        (R.PAPER_RBFN_TEST, R.PAPER_RBFN_RAW_TEST),
        (R.PAPER_RBFN_TEST, reg(0.3, 0.05, 0.022)),
        (R.PAPER_RBFN_TEST, reg(0.3, 0.01, 0.2)),
    ),
    (
        R.rule_p8_ann_raw,
        (reg(0.2, 0.3, 0.15), reg(0.12, 0.2, 0.11), reg(0.04, 0.03, 0.01)),
        (reg(0.2, 0.05, 0.15), reg(0.12, 0.04, 0.011), reg(0.04, 0.03, 0.01)),
        (reg(0.05, 0.05, 0.05), reg(0.04, 0.04, 0.04), reg(0.04, 0.03, 0.01)),
    ),
    (R.rule_p9_whiten_no_scale, (0.05, 0.055, 0.02, 0.2), (0.05, 0.055, 0.02, 0.021), (0.05, 0.5, 0.02, 0.021)),
    (
        R.rule_p10_sigmoid_01_lowest,
        (dict(zip(COMBOS, (0.02, 0.2, 0.05, 0.1))), {c: reg(1, 1, 1) for c in COMBOS}),
        (
            dict(zip(COMBOS, (0.06, 0.2, 0.05, 0.1))),
            {
                "sigmoid [0,1]": reg(0.01, 0.1, 0.1),
                "tanh [-1,1]": reg(0.2, 0.2, 0.2),
                "sigmoid [-1,1]": reg(0.05, 0.05, 0.05),
                "tanh [0,1]": reg(0.1, 0.1, 0.1),
            },
        ),
        (
            dict(zip(COMBOS, (0.06, 0.2, 0.05, 0.1))),
            {
                "sigmoid [0,1]": reg(0.06, 0.06, 0.06),
                "tanh [-1,1]": reg(0.2, 0.2, 0.2),
                "sigmoid [-1,1]": reg(0.05, 0.05, 0.05),
                "tanh [0,1]": reg(0.1, 0.1, 0.1),
            },
        ),
    ),
    (
        R.rule_p11_sigmoid_beats_tanh,
        (reg(0.04, 0.03, 0.01), reg(0.1, 0.1, 0.1)),
        (reg(0.04, 0.3, 0.01), reg(0.1, 0.1, 0.1)),
        (reg(0.4, 0.3, 0.2), reg(0.1, 0.1, 0.1)),
    ),
    (
        R.rule_p12_good_kernels,
        ({"multiquadric": 0.03, "linear": 0.04, "gaussian": 0.3, "inverse": 0.2, "cubic": 0.5},),
        ({"multiquadric": 0.03, "linear": 0.4, "gaussian": 0.3, "inverse": 0.2, "cubic": 0.5},),
        ({"multiquadric": 0.3, "linear": 0.4, "gaussian": 0.03, "inverse": 0.2, "cubic": 0.5},),
    ),
    (
        R.rule_p13_mq_like_linear,
        (R.PAPER_MQ_TEST, R.PAPER_LINEAR_TEST),
        (reg(0.01, 0.043, 0.01), R.PAPER_LINEAR_TEST),
        (reg(0.01, 0.01, 0.01), reg(0.1, 0.1, 0.1)),
    ),
    (R.rule_p14_ann_scale, (R.PAPER_ANN_1500,), (reg(0.05, 0.3, 0.01),), (reg(0.5, 0.3, 0.1),)),
    (R.rule_p15_final_similar, (0.03, 0.05), (0.03, 0.1), (0.01, 0.1)),
    (R.rule_p16_speed, (60.0, 2.0), (10.0, 2.0), (1.0, 2.0)),
    (R.rule_p17_network_count, ([30, 28, 35],), ([30, 18, 35],), ([30, 5, 35],)),
    (R.rule_p18_test_frames, (9,), (12,), (80,)),
    (R.rule_p19_pca, (R.PAPER_PCA,), (reg(4, 3, 5),), (reg(1, 2, 9),)),
]


@pytest.mark.parametrize("rule, holds, partly, fails", CASES, ids=[c[0].__name__ for c in CASES])
def test_rule_holds_partly_fails(rule, holds, partly, fails) -> None:
    assert rule(*holds) == HOLDS
    assert rule(*partly) == PARTLY
    assert rule(*fails) == NOT


def test_every_rule_has_a_quote_and_a_case() -> None:
    tested = {c[0].__name__.split("_")[1].upper() for c in CASES}
    rules = {name.split("_")[1].upper() for name in dir(R) if name.startswith("rule_p")}
    assert tested == rules == set(R.QUOTES)


def test_paper_numbers_pass_their_own_rules() -> None:
    """The paper's figures, put through the rules written from its sentences (the old 'within x1.5' RBFN rule
    failed here: eyes 0.043 -> 1.75)."""
    assert R.rule_p7_rbfn_raw(R.PAPER_RBFN_TEST, R.PAPER_RBFN_RAW_TEST) == HOLDS
    assert R.rule_p13_mq_like_linear(R.PAPER_MQ_TEST, R.PAPER_LINEAR_TEST) == HOLDS
    assert R.rule_p14_ann_scale(R.PAPER_ANN_1500) == HOLDS
    paper_overall_ann = sum(R.PAPER_ANN_1500.values()) / 3
    paper_overall_rbfn = sum(R.PAPER_RBFN_TEST.values()) / 3
    assert R.rule_p15_final_similar(paper_overall_ann, paper_overall_rbfn) == HOLDS
    assert R.rule_p17_network_count([30, 30, 30]) == HOLDS and 30 * 3 * 4 == 360
    assert R.rule_p18_test_frames(R.PAPER_TEST_FRAMES) == HOLDS
    assert R.rule_p19_pca(R.PAPER_PCA) == HOLDS


def test_seed_agreement_and_count_verdict() -> None:
    assert R.seed_agreement([HOLDS, HOLDS, PARTLY, NOT, HOLDS]) == "holds in 3/5 seeds, partly in 1"
    assert R.seed_agreement([NOT] * 5) == "holds in 0/5 seeds"
    with pytest.raises(ValueError):
        R.count_verdict(0, 0)
