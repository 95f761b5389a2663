"""Intervals for one method (Student-t over seeds; one seed: the run's Wilson interval) and for the
difference of two, with the verdict it gives (the rule, and why: docs/report.md, "The verdict").

The difference's 95 % interval is a two-level bootstrap after rliable (Agarwal et al., NeurIPS 2021;
github.com/google-research/rliable), seeds as the unit: per stratum (a task, or task x perturbation) the
seeds are drawn with replacement, independently across strata, then each drawn seed's episodes. higher /
lower: the interval is above / below 0, else not resolved; one seed a side: not resolved (1 seed). An
unresolved interval can still rule out a difference that matters (``ruled_out``: no gain / no loss of a
margin or more). The probability of improvement is rliable's. Draws are seeded by the cell's name: the
page is reproducible.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

LEVEL = 0.95
N_BOOT = 10_000
HIGHER, LOWER, UNRESOLVED = "higher", "lower", "not resolved"


def student_t_interval(values, level: float = LEVEL) -> tuple[float, float, float]:
    """(mean, low, high) of the two-sided Student-t interval for the mean of ``values`` (n >= 2)."""
    from scipy.stats import t

    n = len(values)
    if n < 2:
        raise ValueError(f"a Student-t interval needs at least 2 values, got {n}")
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def rng_for(key: str) -> np.random.Generator:
    return np.random.default_rng(int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little"))


def _ratio(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.divide(a, b, out=np.zeros(np.broadcast(a, b).shape), where=b > 0)


def pooled_rates(counts: np.ndarray) -> np.ndarray:
    """counts (seeds, strata, [trials, full, half]) -> each seed's success over all its episodes."""
    return _ratio((counts[..., 1] + 0.5 * counts[..., 2]).sum(-1), counts[..., 0].sum(-1))


def bootstrap_means(counts: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT) -> np.ndarray:
    """``n_boot`` resampled means over seeds of :func:`pooled_rates` (the module docstring's two levels)."""
    s, k, _ = counts.shape
    c = counts[rng.integers(0, s, size=(n_boot, s, k)), np.arange(k)]   # (boot, seed slot, stratum, 3)
    n, full, half = c[..., 0], c[..., 1], c[..., 2]
    f = rng.binomial(n, _ratio(full, n))                  # a multinomial draw of n episodes: full ones first,
    h = rng.binomial(n - f, _ratio(half, n - full))       # then half successes among the rest
    return _ratio((f + 0.5 * h).sum(-1), n.sum(-1)).mean(-1)


def prob_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's probability of improvement of x over y: x, y (seeds, strata) scores."""
    x, y = np.asarray(x, float)[:, None, :], np.asarray(y, float)[None, :, :]
    return float(((x > y).mean((0, 1)) + 0.5 * (x == y).mean((0, 1))).mean())


@dataclass(frozen=True)
class Difference:
    """method - baseline in one cell: the point difference, its interval, P(improvement), seeds a side."""

    delta: float
    low: float
    high: float
    p_improve: float
    seeds: tuple[int, int]

    @property
    def verdict(self) -> str:
        if min(self.seeds) < 2:
            return f"{UNRESOLVED} (1 seed)"
        return HIGHER if self.low > 0 else LOWER if self.high < 0 else UNRESOLVED


def ruled_out(verdict: str, low: float, high: float, margin: float | None) -> str:
    """``verdict`` with what the interval [low, high] excludes: a gain >= margin (high < margin), a loss
    >= margin (low > -margin), or both (within ±margin). Underpowered is not the same answer as "no
    15-point gain". Only a plain "not resolved" is qualified: a resolved verdict already says more, and
    one seed a side has no seed variance to bound anything."""
    if verdict != UNRESOLVED or margin is None:
        return verdict
    pts = f"{100 * margin:g}"
    no_gain, no_loss = high < margin, low > -margin
    if no_gain and no_loss:
        return f"{UNRESOLVED}; within ±{pts}"
    return f"{UNRESOLVED}; no gain ≥ {pts}" if no_gain else f"{UNRESOLVED}; no loss ≥ {pts}" if no_loss else verdict


def difference(a: np.ndarray, b: np.ndarray, key: str, n_boot: int = N_BOOT, level: float = LEVEL) -> Difference:
    """The difference of two methods' success in a cell from their counts (seeds, strata, 3), the strata
    in the same order on both sides."""
    if a.shape[1:] != b.shape[1:] or not len(a) or not len(b):
        raise ValueError(f"difference: counts of shapes {a.shape} and {b.shape} do not pair up")
    rng = rng_for(key)
    # rounded: equal rates summed in another order must give 0, not -1e-17 (which would read "lower")
    d = np.round(bootstrap_means(a, rng, n_boot) - bootstrap_means(b, rng, n_boot), 12)
    lo, hi = np.quantile(d, [(1 - level) / 2, (1 + level) / 2])
    ra, rb = (_ratio(c[..., 1] + 0.5 * c[..., 2], c[..., 0]) for c in (a, b))
    return Difference(float(pooled_rates(a).mean() - pooled_rates(b).mean()), float(lo), float(hi),
                      prob_improvement(ra, rb), (len(a), len(b)))


def seed_difference(x, y, key: str, n_boot: int = N_BOOT, level: float = LEVEL) -> Difference:
    """The same for one value per seed and no episode level (e.g. a policy's jerk): seeds resampled."""
    x, y, rng = np.asarray(x, float), np.asarray(y, float), rng_for(key)
    d = np.round(rng.choice(x, (n_boot, len(x))).mean(1) - rng.choice(y, (n_boot, len(y))).mean(1), 12)
    lo, hi = np.quantile(d, [(1 - level) / 2, (1 + level) / 2])
    return Difference(float(x.mean() - y.mean()), float(lo), float(hi), prob_improvement(x[:, None], y[:, None]),
                      (len(x), len(y)))
