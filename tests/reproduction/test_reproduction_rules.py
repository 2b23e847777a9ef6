"""Every verdict rule of the reproduction report on constructed numbers: one case that holds, one that partly
holds and one that does not, and the paper's own numbers where the paper gives them (a rule its own figures
fail reads the sentence wrongly)."""

from __future__ import annotations

from types import SimpleNamespace

import pandas as pd
import pytest

from retarget_lab.reproduction import rules as R
from retarget_lab.reproduction.claims import Claim, c_p16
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
        ({"multiquadric": 0.03, "linear": 0.04, "gaussian": 0.3, "inverse": 0.07, "cubic": 0.5},),
        ({"multiquadric": 0.03, "linear": 0.4, "gaussian": 0.3, "inverse": 0.2, "cubic": 0.5},),
    ),
    (
        R.rule_p13_mq_like_linear,
        (R.PAPER_MQ_TEST, R.PAPER_LINEAR_TEST),
        (reg(0.01, 0.043, 0.01), R.PAPER_LINEAR_TEST),
        (reg(0.01, 0.01, 0.01), reg(0.1, 0.1, 0.1)),
    ),
    (R.rule_p14_ann_scale, (R.PAPER_ANN_1500,), (reg(0.05, 0.3, 0.01),), (reg(0.5, 0.3, 0.1),)),
    (R.rule_p15_final_similar, (0.03, 0.05), (0.03, 0.1), (0.01, 0.1)),
    (R.rule_p15_final_similar, (0.03, 0.05), (0.05, 0.03), (0.1, 0.01)),  # the reversed order
    (R.rule_p16_speed, (60.0, 2.0), (10.0, 2.0), (1.0, 2.0)),
    (R.rule_p17_network_count, ([30, 28, 35],), ([30, 18, 35],), ([30, 5, 35],)),
    (R.rule_p18_test_frames, (9,), (12,), (80,)),
    (R.rule_p19_pca, (R.PAPER_PCA,), (reg(4, 3, 5),), (reg(1, 2, 9),)),
]


@pytest.mark.parametrize("rule, holds, partly, fails", CASES, ids=[f"{c[0].__name__}-{k}" for k, c in enumerate(CASES)])
def test_rule_holds_partly_fails(rule, holds, partly, fails) -> None:
    assert rule(*holds) == HOLDS
    assert rule(*partly) == PARTLY
    assert rule(*fails) == NOT
    # a verdict short of "holds" says why; the reason is the rule's, not a generic word
    assert R.reason_of(rule(*partly)) and R.reason_of(rule(*fails))


def test_every_rule_quotes_its_sentence() -> None:
    """Each rule's docstring quotes the sentence it tests (the quote's first eight words, verbatim)."""
    for name in dir(R):
        if name.startswith("rule_p"):
            pid = name.split("_")[1].upper()
            doc = " ".join(getattr(R, name).__doc__.split())
            assert " ".join(R.QUOTES[pid].split()[:8]) in doc, name


GOOD = {"multiquadric": 0.03, "linear": 0.028}
BAD_KERNELS = {"gaussian": 0.3, "cubic": 0.5, "quintic": 0.9, "thin_plate": 0.6}


@pytest.mark.parametrize("inverse", [0.031, 0.035, 0.05, 0.059])
def test_p12_a_kernel_within_the_margin_of_the_good_ones_is_partly(inverse) -> None:
    """The issue's near-miss: inverse 3-17 % above multiquadric (and anything under x2 the worse good one) is
    not 'do not match at all'."""
    verdict = R.rule_p12_good_kernels({**GOOD, **BAD_KERNELS, "inverse": inverse})
    assert verdict == PARTLY and "inverse" in verdict.reason and "margin" in verdict.reason


@pytest.mark.parametrize("inverse", [0.027, 0.029])  # below both; between linear and multiquadric
def test_p12_a_kernel_below_a_good_one_does_not_hold(inverse) -> None:
    verdict = R.rule_p12_good_kernels({**GOOD, **BAD_KERNELS, "inverse": inverse})
    assert verdict == NOT and "below a 'good' kernel" in verdict.reason


def test_p12_paper_numbers_hold() -> None:
    """The paper's multiquadric and linear means (0.043 and 0.1) with the other five far off, as figure 10 shows
    them: holds; and the margin is x2 exactly."""
    mean = {k: sum(v.values()) / 3 for k, v in (("multiquadric", R.PAPER_MQ_TEST), ("linear", R.PAPER_LINEAR_TEST))}
    assert R.rule_p12_good_kernels({**mean, "inverse": 0.5, "gaussian": 0.4, "cubic": 1.0}) == HOLDS
    worse = max(mean.values())
    assert R.rule_p12_good_kernels({**mean, "inverse": 2.01 * worse}) == HOLDS
    assert R.rule_p12_good_kernels({**mean, "inverse": 1.99 * worse}) == PARTLY


@pytest.mark.parametrize("ann, rbfn", [(0.0095, 0.0084), (0.013, 0.0084), (0.012, 0.011), (0.016, 0.0084)])
def test_p15_reversed_order_within_the_window_is_partly(ann, rbfn) -> None:
    """The RBFN below the ANN (the paper's ANN was below its RBFN in every region) does not hold 'very similar'
    as the paper found it, however close; the paper's order within the same window holds."""
    verdict = R.rule_p15_final_similar(ann, rbfn)
    assert verdict == PARTLY and "reversed" in verdict.reason
    assert R.rule_p15_final_similar(rbfn, ann) == HOLDS


def timing(ann: float, fit: float, search: float) -> SimpleNamespace:
    return SimpleNamespace(timing=pd.DataFrame([dict(seed=0, ann_fit_s=ann, rbfn_fit_s=fit, rbfn_search_s=search)]))


def test_p16_judges_the_rbfn_with_its_shape_search() -> None:
    """The issue's numbers: one ANN fit x12 one RBFN fit at a fixed shape, x3.6 the RBFN with its shape search.
    The ratio without the search would hold; the claim's one (with it) is only partly."""
    m = timing(ann=0.6, fit=0.05, search=0.6 / 3.6)
    (args, shown) = c_p16(m, 0, "test")
    assert args == (0.6, pytest.approx(0.6 / 3.6)) and shown["ratio"] == pytest.approx(3.6)
    assert R.rule_p16_speed(0.6, 0.05) == HOLDS  # what the old claim judged: the search left out
    verdict = R.rule_p16_speed(*args)
    assert verdict == PARTLY and "shape search" in verdict.reason
    assert R.rule_p16_speed(*c_p16(timing(ann=60.0, fit=0.5, search=5.0), 0, "test")[0]) == HOLDS


@pytest.mark.parametrize("eyes_without", [0.044, 0.05, 0.064])
def test_p7_eyes_barely_higher_is_not_the_papers_mismatch(eyes_without) -> None:
    """'did not match ... as well ... due to the higher testing error' (0.043 -> 1.75, x40): a rise under x1.5
    is not it."""
    verdict = R.rule_p7_rbfn_raw(R.PAPER_RBFN_TEST, {**R.PAPER_RBFN_RAW_TEST, "eyes": eyes_without})
    assert verdict == PARTLY and "eyes" in verdict.reason


def test_p2_says_it_is_a_proxy_for_a_visual_judgement() -> None:
    for args in ((0.03, 0.045, 0.02, 0.05), (0.05, 0.045, 0.06, 0.05)):
        assert "visual judgement" in R.rule_p2_regions_better(*args).reason


def test_the_claims_table_prints_the_reason_after_the_verdict() -> None:
    partly = R.rule_p15_final_similar(0.013, 0.0084)
    claim = Claim("P15", "c", "q", "p", "e", "r", partly, R.Verdict(HOLDS), "holds in 0/5 seeds", "-", "rule")
    assert claim.verdict.startswith(f"embedded: **partly** — {partly.reason} (holds in 0/5 seeds); rig: **holds** (")


def test_every_rule_has_a_quote_and_a_case() -> None:
    tested = {c[0].__name__.split("_")[1].upper() for c in CASES}
    assert all(isinstance(c[0](*c[1]), R.Verdict) for c in CASES)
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
    for r in R.REGIONS:  # region by region too: the paper's ANN is below its RBFN, within x2
        assert R.rule_p15_final_similar(R.PAPER_ANN_1500[r], R.PAPER_RBFN_TEST[r]) == HOLDS
    assert R.rule_p16_speed(60.0, 5.0) == HOLDS  # 'over a minute' against 'a few seconds'
    assert R.rule_p2_regions_better(0.03, 0.045, 0.02, 0.05) == HOLDS
    assert R.rule_p17_network_count([30, 30, 30]) == HOLDS and 30 * 3 * 4 == 360
    assert R.rule_p18_test_frames(R.PAPER_TEST_FRAMES) == HOLDS
    assert R.rule_p19_pca(R.PAPER_PCA) == HOLDS


def test_seed_agreement_and_count_verdict() -> None:
    assert R.seed_agreement([HOLDS, HOLDS, PARTLY, NOT, HOLDS]) == "holds in 3/5 seeds, partly in 1"
    assert R.seed_agreement([NOT] * 5) == "holds in 0/5 seeds"
    with pytest.raises(ValueError):
        R.count_verdict(0, 0)
