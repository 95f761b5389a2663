"""The verdict rule (uvt.report.stats) and the power calculation (uvt.report.power) on constructed data
whose answer is known: a clear difference, no difference, one seed, seeds that agree, and data simulated
from known variance components (the rule's error rate, and the power the design predicts)."""

import numpy as np
import pytest
from scipy import stats

from uvt.report.power import Cost, at_baseline, cheapest, components, design
from uvt.report.stats import (
    HIGHER,
    LOWER,
    UNRESOLVED,
    Difference,
    bootstrap_means,
    difference,
    paired_difference,
    prob_improvement,
    rng_for,
    ruled_out,
    run_test,
    welch,
)


def cells(*seeds, trials=20):
    """counts (seeds, tasks, [trials, full, half]) from each seed's full successes per task."""
    return np.array([[(trials, f, 0) for f in s] for s in seeds], dtype=np.int64)


def test_a_clear_difference_is_higher_and_its_mirror_lower():
    a = cells([18], [17], [19], [18], [18])        # 90 % vs 20 %, five seeds a side
    b = cells([4], [3], [5], [4], [4])
    d = difference(a, b, "clear")
    assert d.delta == pytest.approx(0.7) and 0 < d.low < 0.7 < d.high and d.verdict == HIGHER
    assert d.p_improve == 1.0 and d.seeds == (5, 5)
    m = difference(b, a, "clear")
    assert m.verdict == LOWER and m.p_improve == 0.0


def test_no_difference_is_not_resolved():
    a = cells([10, 4], [12, 6], [8, 5])
    d = difference(a, a.copy(), "same")
    assert d.delta == 0 and d.low < 0 < d.high and d.verdict == UNRESOLVED
    assert d.p_improve == pytest.approx(0.5)


def test_fewer_than_three_seeds_a_side_is_not_resolved_whatever_the_interval():
    # the episodes alone separate them (20/20 vs 0/20), but nothing says how another seed would do
    d = difference(cells([20]), cells([0]), "one")
    assert np.isnan(d.low) and d.delta == 1.0 and d.verdict == f"{UNRESOLVED} (1 vs 1 seeds)"   # no seed interval
    assert difference(cells([20], [19]), cells([0]), "one").verdict == f"{UNRESOLVED} (2 vs 1 seeds)"
    two = difference(cells([20], [19], [20]), cells([0], [1]), "two")
    assert two.low > 0 and two.verdict == f"{UNRESOLVED} (3 vs 2 seeds)"
    assert difference(cells([20], [19], [20]), cells([0], [1], [0]), "three").verdict == HIGHER


def test_an_unresolved_interval_says_what_it_rules_out():
    def q(low, high, margin=0.15, seeds=(3, 3)):
        d = Difference((low + high) / 2, low, high, 0.5, seeds)
        return ruled_out(d.verdict, d.low, d.high, margin)
    assert q(-0.05, 0.08) == f"{UNRESOLVED}; within ±15"
    assert q(-0.20, 0.08) == f"{UNRESOLVED}; no gain ≥ 15"
    assert q(-0.05, 0.30) == f"{UNRESOLVED}; no loss ≥ 15"
    assert q(-0.30, 0.30) == UNRESOLVED              # too wide to rule anything out
    assert q(-0.05, 0.15) == f"{UNRESOLVED}; no loss ≥ 15"   # reaching +m does not rule it out
    assert q(-0.05, 0.08, margin=None) == UNRESOLVED
    # a resolved verdict already says more; one seed a side bounds nothing (no seed variance)
    assert q(0.02, 0.08) == HIGHER and q(-0.08, -0.02) == LOWER
    assert q(-0.05, 0.08, seeds=(2, 3)) == f"{UNRESOLVED} (2 vs 3 seeds)"


def test_seeds_that_agree_still_carry_their_trial_noise():
    # three seeds at 1/10 vs three at 0/10: a bootstrap over seeds alone gives [+10, +10] points ("higher");
    # redrawing each seed's episodes shows that 3 of 30 episodes cannot tell them apart
    d = difference(cells([1], [1], [1], trials=10), cells([0], [0], [0], trials=10), "agree")
    assert d.low <= 0 < d.high and d.verdict == UNRESOLVED
    zero = difference(cells([0], [0], [0]), cells([0], [0], [0]), "zero")
    assert (zero.low, zero.high, zero.verdict) == (0.0, 0.0, UNRESOLVED)   # exactly 0 is not "lower"


def test_the_seed_to_seed_spread_widens_the_interval():
    steady = cells([50], [50], [50], [50], trials=100)           # 50 % on every seed
    spread = cells([90], [10], [90], [10], trials=100)           # 50 % on average, seeds far apart
    base = cells([30], [30], [30], [30], trials=100)
    assert difference(steady, base, "k").verdict == HIGHER
    assert difference(spread, base, "k").verdict == UNRESOLVED


def test_strata_are_pooled_by_episodes_and_the_draws_are_seeded():
    a, b = cells([10, 2], [14, 4], [12, 0]), cells([6, 2], [8, 2], [7, 1])
    d = difference(a, b, "cell")
    assert d.delta == pytest.approx(((12 + 18 + 12) - (8 + 10 + 8)) / 120)
    assert d == difference(a, b, "cell")        # seeded by the cell's name: another name draws others
    assert not np.array_equal(bootstrap_means(a, rng_for("cell"), 100), bootstrap_means(a, rng_for("other"), 100))
    with pytest.raises(ValueError, match="do not pair up"):
        difference(a, cells([1]), "x")


def test_probability_of_improvement_is_the_mann_whitney_statistic():
    x, y = np.array([0.5, 0.7, 0.2]), np.array([0.5, 0.3])
    u = stats.mannwhitneyu(x, y).statistic
    assert prob_improvement(x[:, None], y[:, None]) == pytest.approx(u / 6)
    # averaged over strata (tasks)
    assert prob_improvement(np.array([[1.0, 0.0]]), np.array([[0.0, 0.0]])) == pytest.approx((1 + 0.5) / 2)


def test_run_level_measures_use_an_exact_permutation_test_over_runs():
    two = run_test([0.24, 0.24], [0.25, 0.26])            # 2 runs a side: 6 splits, p >= 1/3 whatever the gap
    assert two.min_p == pytest.approx(1 / 3) and two.p == pytest.approx(1 / 3)
    assert two.verdict == f"{UNRESOLVED} (2 vs 2 runs, p ≥ 0.33)"
    three = run_test([1.0, 1.1, 0.9], [2.0, 2.2, 1.8])    # 20 splits: the most extreme gives p = 0.1
    assert three.p == pytest.approx(0.1) and three.verdict.startswith(UNRESOLVED)
    five = run_test([1.0, 1.1, 0.9, 1.05, 0.95], [2.0, 2.2, 1.8, 2.1, 1.9])
    assert five.p == pytest.approx(2 / 252) and five.verdict == LOWER and five.delta == pytest.approx(-1.0)
    mixed = run_test([1.0, 2.1, 0.9, 2.0, 1.5], [2.0, 1.0, 1.8, 1.1, 1.6])
    assert mixed.verdict == f"{UNRESOLVED} (p = {mixed.p:.2f})"


def test_welch_interval_and_the_paired_difference():
    x, y = [0.2, 0.3, 0.25], [0.1, 0.05, 0.12]
    low, high, df = welch(x, y)
    ref = stats.ttest_ind(x, y, equal_var=False).confidence_interval()
    assert (low, high) == pytest.approx((ref.low, ref.high)) and df < 4
    assert all(np.isnan(welch([0.1, 0.1], [0.0, 0.0])))          # neither side varies: no t-interval
    p = paired_difference([1.0, 0.5, 0.0, 1.0], [0.5, 0.5, 0.0, 0.5])
    assert p.delta == pytest.approx(0.25) and p.units == 4 and p.low < 0.25 < p.high


def test_a_draw_takes_whole_seeds_for_every_task():
    # two tasks whose seeds are perfectly correlated (a good seed is good at both): drawing whole seeds
    # keeps that, drawing per task averages it away and narrows the spread of the mean
    c = cells([20, 20], [0, 0], [20, 20], [0, 0])
    whole = bootstrap_means(c, rng_for("w"), 4000)
    apart = bootstrap_means(c, rng_for("w"), 4000, whole_seeds=False)
    assert whole.std() > 1.3 * apart.std()


def test_components_recover_known_variances():
    # no seed-to-seed spread: the seeds' rates differ by trial noise alone
    g = cells([10, 2], [10, 2], [10, 2], trials=20)
    c = components([g], ["A", "B"])
    assert c.seed == 0.0 and list(c.per_task["share"]) == [0.5, 0.5]
    sw = [0.25 * 20 / 19, 0.1 * 0.9 * 20 / 19]            # unbiased Bernoulli variances of the two tasks
    assert c.episode == pytest.approx(0.5 * sw[0] + 0.5 * sw[1])
    spread = components([cells([18], [2], [18], [2], trials=20)], ["A"])
    s2 = np.var([0.9, 0.1, 0.9, 0.1], ddof=1)
    assert spread.seed == pytest.approx(s2 - 0.09 * 20 / 19 / 20)
    with pytest.raises(Exception, match="at least 2 seeds"):
        components([cells([3])], ["A"])


def test_design_table_and_cheapest():
    c = components([cells([10, 2], [12, 4], [8, 1], trials=10)], ["A", "B"])
    t = design(c, 0.15, seeds=[3, 10], trials=[10, 40], cost=Cost(100.0, 2.0, 2, 1))
    assert list(t["episodes"]) == [20, 80, 20, 80]
    assert (t.groupby("seeds")["half_width"].diff().dropna() < 0).all()     # more episodes: narrower
    assert (t.groupby("seeds")["power"].diff().dropna() > 0).all()          # more episodes: more power
    assert t.loc[t.seeds == 10, "power"].min() > t.loc[t.seeds == 3, "power"].max()
    assert list(t["cost_s"]) == [3 * (100 + 2 * 20 * 2), 3 * (100 + 2 * 80 * 2), 10 * (100 + 2 * 20 * 2),
                                 10 * (100 + 2 * 80 * 2)]
    best = cheapest(t, 0.3)
    assert best is not None and best.power >= 0.3 and best.cost_s == t[t.power >= 0.3].cost_s.min()
    assert cheapest(t, 0.9999999) is None


def _design(rng, k, trials, base, sd_seed, sd_task):
    """k seeds of one method: a shared effect per seed (one policy on every task) plus a per-task one."""
    q = base[None, :] + rng.normal(0, sd_seed, (k, 1)) + rng.normal(0, sd_task, (k, len(base)))
    q = np.clip(q, 0, 1)
    return np.stack([np.full(q.shape, trials), rng.binomial(trials, q), np.zeros(q.shape, int)], -1)


@pytest.mark.parametrize("whole_seeds", [True, False], ids=["whole-seed draw", "per-task draw"])
def test_the_interval_covers_the_true_difference_with_a_shared_seed_effect(whole_seeds):
    """Designs with a shared seed effect (sd 12 points) and per-task effects (sd 3) on ten tasks, 20 trials
    each: the whole-seed interval covers the true difference at least 93 % of the time at 3 vs 3 and 5 vs 5
    seeds. The per-task draw (the stratified bootstrap the page used before) is asserted to fall short in
    both: the same check that the whole-seed draw passes fails for it."""
    base, sd_seed, sd_task, gain, reps = np.linspace(0.3, 0.7, 10), 0.12, 0.03, 0.1, 200
    big = np.random.default_rng(2)          # the true difference of the clipped rates, by Monte Carlo
    u, e = big.normal(0, sd_seed, (200_000, 1)), big.normal(0, sd_task, (200_000, 10))
    true = np.clip(base + gain + u + e, 0, 1).mean() - np.clip(base + u + e, 0, 1).mean()
    for k in (3, 5):
        rng = np.random.default_rng(k)
        hits = [(d.low <= true <= d.high) for d in
                (difference(_design(rng, k, 20, base + gain, sd_seed, sd_task), _design(rng, k, 20, base, sd_seed,
                                                                                         sd_task),
                            f"cover{k}|{i}", n_boot=1000, whole_seeds=whole_seeds) for i in range(reps))]
        coverage = np.mean(hits)
        assert (coverage >= 0.93) == whole_seeds, (k, coverage)


def test_the_seed_variance_is_a_whole_seed_one_and_a_design_at_a_baseline_uses_its_episode_variance():
    # a seed good at one task is good at the other: the tasks' seed effects add up in the suite rate
    shared = components([cells([18, 18], [2, 2], [18, 18], [2, 2], trials=20)], ["A", "B"])
    crossed = components([cells([18, 2], [2, 18], [18, 2], [2, 18], trials=20)], ["A", "B"])
    assert shared.seed > 0.2 and crossed.seed == 0.0          # the per-task spreads are the same in both
    assert list(shared.per_task["between"]) == pytest.approx(list(crossed.per_task["between"]))
    at = at_baseline(shared, [0.3, 0.6])
    assert at.episode == pytest.approx(0.25) and at.seed == shared.seed
    assert at_baseline(shared, [0.1, 0.2], seed_sd=0.07).seed == pytest.approx(0.0049)
    assert at_baseline(shared, [0.1, 0.2]).episode == pytest.approx(0.2 * 0.8)
    t = design(at_baseline(crossed, [0.3, 0.6], seed_sd=0.07), 0.10, seeds=[3, 6], trials=[10])
    assert t.loc[t.seeds == 3, "half_width"].iloc[0] > t.loc[t.seeds == 6, "half_width"].iloc[0]
    with pytest.raises(Exception, match="at least 2 seeds"):
        design(shared, 0.1, seeds=[1])


def _simulate(rng, k, trials, rates, sd):
    q = np.clip(np.asarray(rates)[None, :] + rng.normal(0, sd, (k, len(rates))), 0, 1)
    return np.stack([np.full(q.shape, trials), rng.binomial(trials, q), np.zeros(q.shape, int)], -1)


def test_the_rule_keeps_its_error_rate_and_the_design_predicts_its_power():
    """Simulated sweeps with known seed-to-seed and trial noise: with no true difference the rule calls
    "higher" at most at its nominal 2.5 %; with a 15-point difference it does so as often as the design says."""
    rng, base, sd, k, trials, n = np.random.default_rng(0), [0.4, 0.45, 0.5], 0.12, 8, 10, 150
    null = [difference(_simulate(rng, k, trials, base, sd), _simulate(rng, k, trials, base, sd), f"n{i}",
                       n_boot=1000).verdict for i in range(n)]
    assert null.count(HIGHER) / n <= 0.04
    hits = [difference(_simulate(rng, k, trials, np.add(base, 0.15), sd), _simulate(rng, k, trials, base, sd),
                       f"h{i}", n_boot=1000).verdict == HIGHER for i in range(n)]
    # the components these sweeps have, as the power module estimates them from 40 of them
    comp = components([_simulate(rng, k, trials, base, sd) for _ in range(40)], ["a", "b", "c"])
    predicted = design(comp, 0.15, [k], [trials])["power"].iloc[0]
    assert abs(np.mean(hits) - predicted) < 0.12, (np.mean(hits), predicted)
