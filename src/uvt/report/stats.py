"""Intervals for one method (Student-t over seeds; one seed: the run's Wilson interval) and for the
difference of two with its verdict: a whole-seed bootstrap (a seed is one policy on every task), widened
for few seeds (Hesterberg's expanded percentile interval), beside Welch's t-interval; run-level measures by
an exact permutation test. Draws are seeded by the cell's name. The rule and why: docs/report.md."""

from __future__ import annotations

import hashlib
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats

LEVEL = 0.95
N_BOOT = 10_000
MIN_SEEDS = 3          # a seed-to-seed variance from fewer seeds is too loose to decide anything
HIGHER, LOWER, UNRESOLVED = "higher", "lower", "not resolved"


def student_t_interval(values, level: float = LEVEL) -> tuple[float, float, float]:
    """(mean, low, high) of the two-sided Student-t interval for the mean of ``values`` (n >= 2)."""
    n = len(values)
    if n < 2:
        raise ValueError(f"a Student-t interval needs at least 2 values, got {n}")
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def rng_for(key: str) -> np.random.Generator:
    return np.random.default_rng(int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little"))


def _ratio(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.divide(a, b, out=np.zeros(np.broadcast(a, b).shape), where=b > 0)


def pooled_rates(counts: np.ndarray) -> np.ndarray:
    """counts (seeds, strata, [trials, full, half]) -> each seed's success over all its episodes."""
    return _ratio((counts[..., 1] + 0.5 * counts[..., 2]).sum(-1), counts[..., 0].sum(-1))


def bootstrap_means(counts: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT,
                    whole_seeds: bool = True) -> np.ndarray:
    """``n_boot`` resampled means over seeds of :func:`pooled_rates`. ``whole_seeds``: one draw of seed
    indices for every stratum (a seed is one policy on all tasks); False: drawn per stratum, independently
    (rliable's stratified bootstrap, right only where each task's runs were trained apart)."""
    s, k, _ = counts.shape
    idx = rng.integers(0, s, size=(n_boot, s, 1 if whole_seeds else k))
    c = counts[np.broadcast_to(idx, (n_boot, s, k)), np.arange(k)]      # (boot, seed slot, stratum, 3)
    n, full, half = c[..., 0], c[..., 1], c[..., 2]
    f = rng.binomial(n, _ratio(full, n))                  # a multinomial draw of n episodes: full ones first,
    h = rng.binomial(n - f, _ratio(half, n - full))       # then half successes among the rest
    return _ratio((f + 0.5 * h).sum(-1), n.sum(-1)).mean(-1)


def prob_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's probability of improvement of x over y: x, y (seeds, strata) scores."""
    x, y = np.asarray(x, float)[:, None, :], np.asarray(y, float)[None, :, :]
    return float(((x > y).mean((0, 1)) + 0.5 * (x == y).mean((0, 1))).mean())


def welch(x, y, level: float = LEVEL) -> tuple[float, float, float]:
    """(low, high, df) of Welch's t-interval for mean(x) - mean(y); nan where a side has < 2 values or
    neither side varies."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if min(len(x), len(y)) < 2 or (x.std() == 0 and y.std() == 0):
        return math.nan, math.nan, math.nan
    with warnings.catch_warnings():      # seeds that agree to the last digit: scipy warns, the interval holds
        warnings.simplefilter("ignore", RuntimeWarning)
        r = stats.ttest_ind(x, y, equal_var=False)
        ci = r.confidence_interval(level)
    return float(ci.low), float(ci.high), float(r.df)


@dataclass(frozen=True)
class Paired:
    """method - baseline by (task, init state), where both sides ran the same init states: the units are
    init states (each the mean over a side's seeds), so it holds no seed-to-seed variance."""

    delta: float
    low: float
    high: float
    units: int


@dataclass(frozen=True)
class Difference:
    """method - baseline in one cell: the point difference, the whole-seed interval, Welch's t-interval
    over the seeds' means, P(improvement), seeds a side, and the paired difference where there is one."""

    delta: float
    low: float
    high: float
    p_improve: float
    seeds: tuple[int, int]
    t_low: float = math.nan
    t_high: float = math.nan
    paired: Paired | None = None

    @property
    def verdict(self) -> str:
        if min(self.seeds) < MIN_SEEDS:
            return f"{UNRESOLVED} ({self.seeds[0]} vs {self.seeds[1]} seeds)"
        return HIGHER if self.low > 0 else LOWER if self.high < 0 else UNRESOLVED


def ruled_out(verdict: str, low: float, high: float, margin: float | None) -> str:
    """``verdict`` with what the interval [low, high] excludes: a gain >= margin (high < margin), a loss
    >= margin (low > -margin), or both (within ±margin). Underpowered is not the same answer as "no
    15-point gain". Only a plain "not resolved" is qualified: a resolved verdict already says more, and
    too few seeds give no seed variance to bound anything."""
    if verdict != UNRESOLVED or margin is None:
        return verdict
    pts = f"{100 * margin:g}"
    no_gain, no_loss = high < margin, low > -margin
    if no_gain and no_loss:
        return f"{UNRESOLVED}; within ±{pts}"
    return f"{UNRESOLVED}; no gain ≥ {pts}" if no_gain else f"{UNRESOLVED}; no loss ≥ {pts}" if no_loss else verdict


def _expand(draws: np.ndarray, point: float, n: int) -> np.ndarray:
    """A side's bootstrap means with their spread widened by sqrt(n / (n - 1)) (the plug-in variance of n
    seeds is (n - 1) / n of the unbiased one)."""
    return point + math.sqrt(n / (n - 1)) * (draws - point) if n > 1 else draws


def difference(a: np.ndarray, b: np.ndarray, key: str, n_boot: int = N_BOOT, level: float = LEVEL,
               whole_seeds: bool = True) -> Difference:
    """The difference of two methods' success in a cell from their counts (seeds, strata, 3), the strata
    in the same order on both sides (the module docstring's interval)."""
    if a.shape[1:] != b.shape[1:] or not len(a) or not len(b):
        raise ValueError(f"difference: counts of shapes {a.shape} and {b.shape} do not pair up")
    rng = rng_for(key)
    ra, rb = pooled_rates(a), pooled_rates(b)
    delta = float(ra.mean() - rb.mean())
    sa, sb = (_ratio(c[..., 1] + 0.5 * c[..., 2], c[..., 0]) for c in (a, b))
    if min(len(a), len(b)) < 2:          # one seed a side: no seed-to-seed variance, so no seed interval
        return Difference(delta, math.nan, math.nan, prob_improvement(sa, sb), (len(a), len(b)))
    t_low, t_high, df = welch(ra, rb, level)
    if math.isnan(df):                       # no spread between seeds on either side: the pooled df
        df = max(len(a) + len(b) - 2, 1)
    widen = float(stats.t.ppf((1 + level) / 2, df) / stats.norm.ppf((1 + level) / 2))
    d = (_expand(bootstrap_means(a, rng, n_boot, whole_seeds), ra.mean(), len(a))
         - _expand(bootstrap_means(b, rng, n_boot, whole_seeds), rb.mean(), len(b)))
    # rounded: equal rates summed in another order must give 0, not -1e-17 (which would read "lower")
    lo, hi = np.round(delta + widen * (np.quantile(d, [(1 - level) / 2, (1 + level) / 2]) - delta), 12)
    lo, hi = max(lo, -1.0), min(hi, 1.0)         # widened past what a difference of two rates can be
    return Difference(delta, float(lo), float(hi), prob_improvement(sa, sb), (len(a), len(b)), t_low, t_high)


def paired_difference(a: np.ndarray, b: np.ndarray, level: float = LEVEL) -> Paired:
    """``a``, ``b``: (init states,) mean score over each side's seeds, in the same order; the t-interval
    over the init states' differences."""
    d = np.asarray(a, float) - np.asarray(b, float)
    if len(d) < 2 or d.std() == 0:
        return Paired(float(d.mean()), float(d.mean()), float(d.mean()), len(d))
    ci = stats.ttest_1samp(d, 0.0).confidence_interval(level)
    return Paired(float(d.mean()), float(ci.low), float(ci.high), len(d))


@dataclass(frozen=True)
class RunTest:
    """A run-level measure (one value per run) of a group against a baseline group: the difference of the
    means, the exact permutation test's two-sided p over runs, and the smallest p the design allows."""

    delta: float
    p: float
    min_p: float
    runs: tuple[int, int]

    @property
    def verdict(self) -> str:
        if self.min_p > 1 - LEVEL:
            return f"{UNRESOLVED} ({self.runs[0]} vs {self.runs[1]} runs, p ≥ {self.min_p:.2f})"
        if self.p > 1 - LEVEL:
            return f"{UNRESOLVED} (p = {self.p:.2f})"
        return HIGHER if self.delta > 0 else LOWER


def run_test(x, y) -> RunTest:
    """Exact permutation test of mean(x) - mean(y) over every split of the runs (scipy)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    delta = float(x.mean() - y.mean())
    if min(len(x), len(y)) < 1:
        raise ValueError("run_test: a side has no run")
    min_p = min(1.0, 2 / math.comb(len(x) + len(y), len(x)))     # both most extreme splits
    r = stats.permutation_test((x, y), lambda u, v: np.mean(u) - np.mean(v), permutation_type="independent",
                               n_resamples=math.inf, alternative="two-sided")
    return RunTest(delta, float(r.pvalue), min_p, (len(x), len(y)))
