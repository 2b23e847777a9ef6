"""The verdict rules of the reproduction report: one pure function per claim of Costigan, Prasad & McDonnell
(2014), written from the sentence of the paper it tests (`QUOTES`, quoted in the report beside the rule).

Every rule takes plain numbers (MSEs in weight units, epochs, counts, seconds) and returns a `Verdict`: one of
`VERDICTS` (it compares equal to the plain string) carrying `reason`, the condition that made it "partly" or
"does not hold" (or a caveat a "holds" keeps), which the report's table prints after the verdict. Where the
paper's numbers give an order (the ANN below the RBFN, the good kernels far below the others), the order is
part of the rule: a ratio window alone would pass the reversed order.
The report applies each rule to the medians over seeds for the verdict, and to every seed on its own to say in
how many seeds it holds. Rules never test what the paper does not say: where the paper's own numbers would
fail a reading of a sentence (the eyes' RBFN error without whitening goes 0.043 -> 1.75 while the paper calls
the RBFN "almost the same"), the rule follows the numbers the paper gives, and
tests/reproduction/test_reproduction_rules.py checks that the paper's own values pass.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

HOLDS, PARTLY, NOT = "holds", "partly", "does not hold"
VERDICTS = (HOLDS, PARTLY, NOT)


class Verdict(str):
    """A verdict string (== "holds" / "partly" / "does not hold") with the reason behind it."""

    reason: str

    def __new__(cls, verdict: str, reason: str = "") -> Verdict:
        if verdict not in VERDICTS:
            raise ValueError(f"unknown verdict {verdict!r}")
        out = super().__new__(cls, verdict)
        out.reason = reason
        return out

    def text(self) -> str:
        """'partly — the reason' (the verdict alone when there is no reason)."""
        return f"{self} — {self.reason}" if self.reason else str(self)


def reason_of(verdict: str) -> str:
    return getattr(verdict, "reason", "")


REGIONS = ("upper", "eyes", "lower")

# The sentences the rules test, verbatim from the paper (section in brackets).
QUOTES: dict[str, str] = {
    "P1": "Without regions, the RBFN had a minimum training error of 2.5×10−31 and minimum testing error of 0.045. "
    "With regions, 1.7×10−31(training error) and 0.076 (testing error) for the upper face, 9.63×10−31 (training "
    "error) and 0.043 (testing error) for the eye region and 8.4×10−31 (training error) and 0.018 (testing error) "
    "for the lower face (figure 5). [5.1]",
    "P2": "In our preliminary experiments, the whole face was also used but the results were found to be poor "
    "compared to using regions. [4.1]",
    "P3": "A shape parameter of 0 produced the lowest error values with and without regions. [5.1]",
    "P4": "For the ANN, the minimum training error appears to be approximately the same with and without regions at "
    "roughly 0.01. [5.1]",
    "P5": "The minimum testing error appears to be close to the RBFN equivalents at 1000-1500 epochs. [5.1]",
    "P6": "While the training error remained low, the testing error appeared to start rising again at around "
    "1000-1500 epochs for each of the ANN regions. [figure 6]",
    "P7": "The RFBN appeared to perform almost the same with and without data whitening and scaling, although "
    "eyelid motion did not match the source video as well without whitening and scaling due to the higher "
    "testing error. [5.1]",
    "P8": "Without whitening and scaling, the testing error increased significantly for the ANN, with the testing "
    "error generally staying above 0.1 for all three regions (figure 7). [5.1]",
    "P9": "When whitening was applied without scaling, the RBFN was relatively unaffected but the ANN still "
    "produced low quality facial expressions. [5.1]",
    "P10": "The lowest testing errors were found using a range of [0,1] with the sigmoid hidden layer. [5.1]",
    "P11": "For ANNs, the sigmoid activation function gave a lower testing error than the tanh activation "
    "function. [figure 9]",
    "P12": "The output of the inverse, gaussian, cubic, quintic and thin plate basis functions do not match the "
    "input expression at all but the multiquadric and linear basis functions performed quite well. [5.2]",
    "P13": "For the 3 regions, the multiquadric gave minimum testing errors of 0.077, 0.043 and 0.01 with a shape "
    "parameter of 0. The linear basis function gave: 0.077, 0.043 and 0.18 (the linear basis function does not use "
    "a shape parameter). This explains why their performance was so similar [5.2]",
    "P14": "We found good results at 1500 epochs with a testing error of about 0.04, 0.03 and 0.01 for the three "
    "regions (figure 12). [5.3]",
    "P15": "The testing error of the final ANN and RBFN systems proved to be very similar. [6]",
    "P16": "The RBFNs with their single matrix operation were much faster to train, taking only seconds, ANNs on "
    "the other hand, could take several minutes. [6]",
    "P17": "This resulted in approximately 30 ANNs trained per region across the 3 regions for each of the 4 PCA "
    "variances tested or approximately 360 ANNs trained in total [5.3]",
    "P18": "A testing dataset was also generated by inspecting the testing clips and selecting 9 frames and "
    "manually retargeting them in the same way as the training dataset. [4]",
    "P19": "This meant the upper face, eye and lower face regions were reduced to 4, 7 and 5 principal components "
    "respectively in the final setup. [4.1]",
}

# The paper's numbers the rules compare with (weight-unit MSE, epochs, counts).
PAPER_RBFN_TEST = {"upper": 0.076, "eyes": 0.043, "lower": 0.018}
PAPER_RBFN_FACE_TEST = 0.045
PAPER_RBFN_RAW_TEST = {"upper": 0.072, "eyes": 1.75, "lower": 0.022}
PAPER_MQ_TEST = {"upper": 0.077, "eyes": 0.043, "lower": 0.01}
PAPER_LINEAR_TEST = {"upper": 0.077, "eyes": 0.043, "lower": 0.18}
PAPER_ANN_1500 = {"upper": 0.04, "eyes": 0.03, "lower": 0.01}
PAPER_FINAL_EPOCHS = 1500  # the epoch of that claim (5.3): what P14 reads, whatever epochs the preset runs
PAPER_ANN_TRAIN_MIN = 0.01
PAPER_EPOCHS = (1000, 1500)
PAPER_NETWORKS_PER_REGION = 30
PAPER_TEST_FRAMES = 9
PAPER_PCA = {"upper": 4, "eyes": 7, "lower": 5}

# The tolerances, each the reading of one word of the paper.
INTERPOLATES = 1e-12  # "2.5×10−31": zero up to float64 round-off of a least-squares solve
ROUGHLY = 3.0  # "roughly 0.01": within a factor 3
SAME = 2.0  # "approximately the same", "close to", "about": within a factor 2
ALMOST_SAME = 1.5  # "almost the same", "relatively unaffected", "so similar": within a factor 1.5
EPOCH_SLACK = (750, 2000)  # "around 1000-1500 epochs", read off a figure: some slack either side
RISE = 1.05  # "start rising again": the last epoch's MSE at least 5 % above the minimum
ABOVE = 0.1  # "staying above 0.1"
SIGNIFICANTLY = 1.5  # "increased significantly": at least x1.5
SECONDS_VS_MINUTES = 10.0  # "seconds" versus "several minutes": at least x10 (x2 for partly)
NOT_AT_ALL = 2.0  # "do not match ... at all" beside "performed quite well": every bad kernel >= x2 the good ones


def count_verdict(n_ok: int, n: int, reason: str = "") -> Verdict:
    """All of n conditions -> holds, some -> partly, none -> does not hold."""
    if n <= 0:
        raise ValueError("a rule needs at least one condition")
    return Verdict(HOLDS if n_ok == n else (PARTLY if n_ok > 0 else NOT), reason)


def tally(conditions: Mapping[str, bool], caveat: str = "") -> Verdict:
    """count_verdict over named conditions, the reason naming those that failed (`caveat` appended)."""
    failed = [name for name, ok in conditions.items() if not ok]
    reason = "; ".join(filter(None, [f"not met: {', '.join(failed)}" if failed else "", caveat]))
    return count_verdict(len(conditions) - len(failed), len(conditions), reason)


def within(a: float, b: float, factor: float) -> bool:
    """a and b positive and within a factor of each other."""
    return a > 0 and b > 0 and 1 / factor <= a / b <= factor


def rule_p1_interpolates(train_mse: Mapping[str, float]) -> Verdict:
    """P1: 'Without regions, the RBFN had a minimum training error of 2.5×10−31 and minimum testing error of 0.045.
    With regions, 1.7×10−31(training error) and 0.076 (testing error) for the upper face, 9.63×10−31 (training
    error) and 0.043 (testing error) for the eye region and 8.4×10−31 (training error) and 0.018 (testing error) for
    the lower face (figure 5).' Read as: the RBFN's training error is zero (round-off) in every region and for the
    whole face: all -> holds, some -> partly. The paper's test values are another data set's and are compared in P7
    / P13 / P15 only through ratios."""
    return tally({f"{r} train MSE <= {INTERPOLATES:g}": v <= INTERPOLATES for r, v in train_mse.items()})


def rule_p2_regions_better(rbfn_regions: float, rbfn_face: float, ann_regions: float, ann_face: float) -> Verdict:
    """P2: 'In our preliminary experiments, the whole face was also used but the results were found to be poor
    compared to using regions.' The paper gives no number: 'poor' was its judgement of the animation (it
    reports no whole-face ANN error at all). We can only score an MSE ordering, a proxy: the regional
    system's overall test MSE below the whole-face one, for the RBFN and for the ANN: both -> holds, one ->
    partly. Every verdict says it is a proxy for a visual judgement."""
    caveat = "an MSE ordering standing in for the paper's visual judgement"
    return tally(
        {"RBFN regions < face": rbfn_regions < rbfn_face, "ANN regions < face": ann_regions < ann_face}, caveat
    )


def rule_p3_shape_zero(gap: Mapping[str, float]) -> Verdict:
    """P3: 'A shape parameter of 0 produced the lowest error values with and without regions.' Read as: 'a shape
    parameter of 0 produced the lowest error': our grid holds only positive values, so the reading is that the error
    keeps falling towards 0, i.e. the chosen value is the grid's lowest. `gap` per region (and 'face'): the chosen
    value minus the grid's lowest (0 = chosen at the lowest; a median over seeds is 0 when most seeds chose it).
    Zero in every region -> holds, in some -> partly."""
    return tally({f"{r} at the grid's lowest": g <= 1e-9 for r, g in gap.items()})


def rule_p4_ann_train(train_regions: float, train_face: float) -> Verdict:
    """P4: 'For the ANN, the minimum training error appears to be approximately the same with and without regions at
    roughly 0.01.' Read as: the minimum training MSE of the ANN is 'roughly 0.01' (within x3) with and without
    regions, and the two are 'approximately the same' (within x2): three conditions, all -> holds, some -> partly."""
    return tally(
        {
            f"regions within x{ROUGHLY:g} of 0.01": within(train_regions, PAPER_ANN_TRAIN_MIN, ROUGHLY),
            f"face within x{ROUGHLY:g} of 0.01": within(train_face, PAPER_ANN_TRAIN_MIN, ROUGHLY),
            f"regions within x{SAME:g} of face": within(train_regions, train_face, SAME),
        }
    )


def rule_p5_ann_close_to_rbfn(
    ann_min: Mapping[str, float], ann_epoch: Mapping[str, int], rbfn: Mapping[str, float]
) -> Verdict:
    """P5: 'The minimum testing error appears to be close to the RBFN equivalents at 1000-1500 epochs.' Read as: per
    region, the ANN's minimum test MSE is 'close to' (within x2) the RBFN's and lies 'at 1000-1500 epochs' (with
    EPOCH_SLACK): a region counts if both; all regions -> holds, some -> partly."""
    lo, hi = EPOCH_SLACK
    conditions = {}
    for r in ann_min:
        conditions[f"{r} within x{SAME:g} of the RBFN"] = within(ann_min[r], rbfn[r], SAME)
        conditions[f"{r} minimum at {lo}-{hi} epochs"] = lo <= ann_epoch[r] <= hi
    return _per_region(conditions, ann_min)


def _per_region(conditions: Mapping[str, bool], regions) -> Verdict:
    """count_verdict counting regions (a region counts when all its conditions hold), the reason naming the
    failed conditions."""
    ok = sum(all(v for k, v in conditions.items() if k.split(" ", 1)[0] == r) for r in regions)
    failed = [k for k, v in conditions.items() if not v]
    return count_verdict(ok, len(list(regions)), f"not met: {', '.join(failed)}" if failed else "")


def rule_p6_rises(min_epoch: Mapping[str, int], min_mse: Mapping[str, float], end_mse: Mapping[str, float]) -> Verdict:
    """P6: 'While the training error remained low, the testing error appeared to start rising again at around
    1000-1500 epochs for each of the ANN regions.' Read as: 'start rising again at around 1000-1500 epochs for each
    of the ANN regions': per region the minimum of the test curve lies in EPOCH_SLACK and the last epoch is >= RISE
    x the minimum; all -> holds, some -> partly."""
    lo, hi = EPOCH_SLACK
    conditions = {}
    for r in min_epoch:
        conditions[f"{r} minimum at {lo}-{hi} epochs"] = lo <= min_epoch[r] <= hi
        conditions[f"{r} rises >= {RISE:g} x its minimum by the end"] = end_mse[r] >= RISE * min_mse[r]
    return _per_region(conditions, min_epoch)


def rule_p7_rbfn_raw(with_ws: Mapping[str, float], without_ws: Mapping[str, float]) -> Verdict:
    """P7: 'The RFBN appeared to perform almost the same with and without data whitening and scaling, although
    eyelid motion did not match the source video as well without whitening and scaling due to the higher
    testing error.' (the paper: 0.076 -> 0.072 upper, 0.043 -> 1.75 eyes, 0.018 -> 0.022 lower): upper and
    lower 'almost the same' (within x1.5), and the eyes' error higher without by enough to be seen in the
    animation: at least x1.5 ('significantly', SIGNIFICANTLY; the paper's is x40; a 1 % rise, which the old
    '>' passed, is not 'did not match as well'); three conditions, all -> holds, some -> partly."""
    return tally(
        {
            f"upper within x{ALMOST_SAME:g}": within(without_ws["upper"], with_ws["upper"], ALMOST_SAME),
            f"lower within x{ALMOST_SAME:g}": within(without_ws["lower"], with_ws["lower"], ALMOST_SAME),
            f"eyes >= x{SIGNIFICANTLY:g} higher without": without_ws["eyes"] >= SIGNIFICANTLY * with_ws["eyes"],
        }
    )


def rule_p8_ann_raw(
    raw_median: Mapping[str, float], raw_min: Mapping[str, float], with_min: Mapping[str, float]
) -> Verdict:
    """P8: 'Without whitening and scaling, the testing error increased significantly for the ANN, with the testing
    error generally staying above 0.1 for all three regions (figure 7).' Read as: per region, without whitening and
    scaling the ANN's test curve 'generally stays above 0.1' (its median over epochs > 0.1) and its minimum
    'increased significantly' (>= x1.5 the minimum with them); a region counts if both; all three -> holds, some ->
    partly."""
    conditions = {}
    for r in raw_median:
        conditions[f"{r} median over epochs > {ABOVE:g}"] = raw_median[r] > ABOVE
        conditions[f"{r} minimum >= x{SIGNIFICANTLY:g} the one with"] = raw_min[r] >= SIGNIFICANTLY * with_min[r]
    return _per_region(conditions, raw_median)


def rule_p9_whiten_no_scale(
    rbfn_with: float, rbfn_whiten_only: float, ann_with: float, ann_whiten_only: float
) -> Verdict:
    """P9: 'When whitening was applied without scaling, the RBFN was relatively unaffected but the ANN still
    produced low quality facial expressions.' Read as: whitening without scaling leaves the RBFN 'relatively
    unaffected' (overall test MSE within x1.5) while the ANN 'still' does worse (its minimum test MSE >= x1.5 the
    one with scaling): both -> holds, one -> partly."""
    return tally(
        {
            f"RBFN within x{ALMOST_SAME:g}": within(rbfn_whiten_only, rbfn_with, ALMOST_SAME),
            f"ANN >= x{SIGNIFICANTLY:g} worse": ann_whiten_only >= SIGNIFICANTLY * ann_with,
        }
    )


def rule_p10_sigmoid_01_lowest(overall: Mapping[str, float], per_region: Mapping[str, Mapping[str, float]]) -> Verdict:
    """P10: 'The lowest testing errors were found using a range of [0,1] with the sigmoid hidden layer.' Read as:
    'the lowest testing errors ... [0,1] with the sigmoid': among the activation x range combinations ('sigmoid
    [0,1]', 'tanh [-1,1]', ...), sigmoid [0,1] has the lowest overall test MSE -> holds; else the lowest in at least
    one region -> partly; else does not hold."""
    best = "sigmoid [0,1]"
    if overall[best] <= min(overall.values()):
        return Verdict(HOLDS)
    winner = min(overall, key=overall.get)
    regions = [r for r in per_region[best] if per_region[best][r] <= min(v[r] for v in per_region.values())]
    reason = f"{winner} lowest overall" + (f"; sigmoid [0,1] lowest only in {', '.join(regions)}" if regions else "")
    return Verdict(PARTLY if regions else NOT, reason)


def rule_p11_sigmoid_beats_tanh(sigmoid: Mapping[str, float], tanh: Mapping[str, float]) -> Verdict:
    """P11: 'For ANNs, the sigmoid activation function gave a lower testing error than the tanh activation
    function.' [figure 9, each on its own range] No margin is stated, so a plain order: per region sigmoid <
    tanh; all -> holds, some -> partly."""
    return tally({f"{r} sigmoid < tanh": sigmoid[r] < tanh[r] for r in sigmoid})


def rule_p12_good_kernels(mean_test: Mapping[str, float]) -> Verdict:
    """P12: 'The output of the inverse, gaussian, cubic, quintic and thin plate basis functions do not match the
    input expression at all but the multiquadric and linear basis functions performed quite well.' Two
    classes, far apart: 'not at all' beside 'quite well' is read as a clear margin, every other kernel's mean
    test MSE over regions at least NOT_AT_ALL (x2) the worse of multiquadric and linear (a kernel within
    x2 of a good one would look about as good, not 'not at all'). All clear -> holds; another kernel within
    the margin -> partly; another kernel below multiquadric or linear -> does not hold (the two classes
    are not separated at all)."""
    good = ("multiquadric", "linear")
    worse_good = max(good, key=lambda k: mean_test[k])
    best_other = min((k for k in mean_test if k not in good), key=lambda k: mean_test[k])
    ratio = mean_test[best_other] / mean_test[worse_good] if mean_test[worse_good] > 0 else float("inf")
    shown = f"{best_other} {mean_test[best_other]:.3g} vs {worse_good} {mean_test[worse_good]:.3g} (x{ratio:.2f})"
    if ratio < 1:
        return Verdict(NOT, f"{shown}: below a 'good' kernel")
    if ratio < NOT_AT_ALL:
        return Verdict(PARTLY, f"{shown}: within the x{NOT_AT_ALL:g} margin of 'do not match at all'")
    return Verdict(HOLDS)


def rule_p13_mq_like_linear(mq: Mapping[str, float], linear: Mapping[str, float]) -> Verdict:
    """P13: 'For the 3 regions, the multiquadric gave minimum testing errors of 0.077, 0.043 and 0.01 with a shape
    parameter of 0. The linear basis function gave: 0.077, 0.043 and 0.18 (the linear basis function does not use a
    shape parameter). This explains why their performance was so similar' Read as: multiquadric and linear 'so
    similar' (the paper: equal in two regions, x18 apart in the lower face): per region within x1.5; at least two
    regions -> holds, one -> partly."""
    apart = [r for r in mq if not within(mq[r], linear[r], ALMOST_SAME)]
    n = len(mq) - len(apart)
    reason = f"more than x{ALMOST_SAME:g} apart in {', '.join(apart)}" if apart else ""
    return Verdict(HOLDS if n >= 2 else (PARTLY if n == 1 else NOT), reason)


def rule_p14_ann_scale(at_1500: Mapping[str, float]) -> Verdict:
    """P14: 'We found good results at 1500 epochs with a testing error of about 0.04, 0.03 and 0.01 for the three
    regions (figure 12).' Read as: 'about 0.04, 0.03 and 0.01': per region within x2 of the paper's value; all ->
    holds, some -> partly. The same units (weights in [0, 1]) but other data: a comparison of scale."""
    return tally(
        {
            f"{r} within x{SAME:g} of {PAPER_ANN_1500[r]:g}": within(v, PAPER_ANN_1500[r], SAME)
            for r, v in at_1500.items()
        }
    )


def rule_p15_final_similar(ann: float, rbfn: float) -> Verdict:
    """P15: 'The testing error of the final ANN and RBFN systems proved to be very similar.' The sentence names
    no order, but the paper's numbers do: the final ANN's 0.04 / 0.03 / 0.01 (5.3) are below the RBFN's
    0.076 / 0.043 / 0.018 (5.1) in every region, x0.5-0.7. 'Very similar' is read as within x2 (the paper's
    own gap fits), and the paper's order as part of the claim: ANN <= RBFN within x2 -> holds; within x2 but
    the order reversed (the RBFN lower) -> partly, with that reason; within x4 -> partly; else does not hold."""
    ratio = f"ANN {ann:.3g} vs RBFN {rbfn:.3g}"
    if within(ann, rbfn, SAME):
        if ann <= rbfn:
            return Verdict(HOLDS)
        return Verdict(PARTLY, f"{ratio}: the order is reversed (the paper's ANN was below its RBFN)")
    if within(ann, rbfn, 2 * SAME):
        return Verdict(PARTLY, f"{ratio}: more than x{SAME:g} apart")
    return Verdict(NOT, f"{ratio}: more than x{2 * SAME:g} apart")


def rule_p16_speed(ann_seconds: float, rbfn_seconds: float) -> Verdict:
    """P16: 'The RBFNs with their single matrix operation were much faster to train, taking only seconds, ANNs
    on the other hand, could take several minutes.' and 'it only took a few seconds to train the RBFN network
    to the final standard ... It took over a minute to train a single ANN' [6]. The RBFN's side is its fit
    *to the final standard*, i.e. with its shape-parameter search (every grid value fitted and scored), not
    one fit at a fixed shape; the ANN's is its fit at the final topologies (`ann_fit_s`: one network per region,
    1500 epochs; both sides cover the three regions). 'Seconds' against 'minutes' is x10 or more
    (a few seconds against over a minute): >= x10 -> holds, >= x2 -> partly."""
    ratio = ann_seconds / rbfn_seconds if rbfn_seconds > 0 else float("inf")
    if ratio >= SECONDS_VS_MINUTES:
        return Verdict(HOLDS)
    reason = f"the ANN fit is x{ratio:.2g} the RBFN's fit with its shape search (x{SECONDS_VS_MINUTES:g} needed)"
    return Verdict(PARTLY if ratio >= 2 else NOT, reason)


def rule_p17_network_count(per_region: Sequence[int]) -> Verdict:
    """P17: 'This resulted in approximately 30 ANNs trained per region across the 3 regions for each of the 4 PCA
    variances tested or approximately 360 ANNs trained in total' Read as: 'approximately 30 ANNs trained per
    region': our search's topologies per region within x1.5 of 30 (20-45) in every region -> holds; within x2 in
    every region -> partly."""
    if all(within(n, PAPER_NETWORKS_PER_REGION, ALMOST_SAME) for n in per_region):
        return Verdict(HOLDS)
    reason = f"{list(per_region)} per region, not all within x{ALMOST_SAME:g} of {PAPER_NETWORKS_PER_REGION}"
    return Verdict(PARTLY if all(within(n, PAPER_NETWORKS_PER_REGION, SAME) for n in per_region) else NOT, reason)


def rule_p18_test_frames(n_test: int) -> Verdict:
    """P18: 'A testing dataset was also generated by inspecting the testing clips and selecting 9 frames and
    manually retargeting them in the same way as the training dataset.' Read as: '9 frames' in the testing set:
    exactly 9 -> holds; 5-20 (a mean as noisy as the paper's, within about x2) -> partly; otherwise (a larger test
    set, whose means are far less noisy) -> does not hold."""
    if n_test == PAPER_TEST_FRAMES:
        return Verdict(HOLDS)
    reason = f"{n_test} test frames against the paper's {PAPER_TEST_FRAMES}"
    return Verdict(PARTLY if within(n_test, PAPER_TEST_FRAMES, 2.25) else NOT, reason)


def rule_p19_pca(components: Mapping[str, int]) -> Verdict:
    """P19: 'This meant the upper face, eye and lower face regions were reduced to 4, 7 and 5 principal components
    respectively in the final setup.' Read as: '4, 7 and 5 principal components' at 85 % variance: per region within
    +-1 of the paper's count; all -> holds, some -> partly."""
    return tally({f"{r} {n} within 1 of {PAPER_PCA[r]}": abs(n - PAPER_PCA[r]) <= 1 for r, n in components.items()})


def seed_agreement(verdicts: Sequence[str]) -> str:
    """'k/n seeds hold' (with the number partly): how stable a verdict on the medians is."""
    n = len(verdicts)
    holds = sum(v == HOLDS for v in verdicts)
    partly = sum(v == PARTLY for v in verdicts)
    return f"holds in {holds}/{n} seeds" + (f", partly in {partly}" if partly else "")
