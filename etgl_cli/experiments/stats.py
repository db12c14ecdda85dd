"""Few-run statistics for RL results (Agarwal et al. 2021, "Deep RL at the Edge of the
Statistical Precipice"; the ``rliable`` library): the interquartile mean, stratified bootstrap
confidence intervals and the probability of improvement.

Scores come as a matrix ``scores[run, column]``: one row per run (seed), one column per
statistic read from it (final success, best success, success at 1M frames, ... or one column
per evaluation point of a curve). For every column:

    IQM = mean of the runs left after dropping floor(n / 4) from each end of the sorted
          scores (scipy.stats.trim_mean(x, 0.25), rliable's ``aggregate_iqm``);
    CI  = the (1 - c) / 2 and (1 + c) / 2 percentiles of the IQM over ``reps`` resamples that
          draw n runs with replacement (rliable's ``StratifiedBootstrap``, columns as its
          tasks: runs are resampled independently within each column; with one environment
          per table, this is the percentile bootstrap over runs).

Probability of improvement of X over Y (rliable's ``probability_of_improvement``, the
Mann-Whitney U statistic over nx * ny): P(X > Y) = mean over all pairs (x_i, y_j) of
1{x_i > y_j} + 0.5 * 1{x_i = y_j}, so P(X > Y) + P(Y > X) = 1; its CI resamples the runs of
X and of Y independently (rliable's ``StratifiedIndependentBootstrap``).

Two backends compute the same estimators: ``rliable`` (used when it imports: the ``report``
extra, ``pip install -e '.[report]'``) and ``numpy`` (the same formulas, vectorised; used when
rliable is missing or fails to import). Point estimates agree exactly; intervals agree up to
the bootstrap's Monte-Carlo error (different random draws).

Reproducibility: rliable 1.2.0's bootstrap draws its resamples from numpy's *global* random
state (``np.random.choice`` in ``StratifiedBootstrap.update_indices``) and ignores the
``random_state`` argument it accepts (checked: two seeds give the same interval, two global
seeds different ones). So the rliable backend seeds the global state with ``seed`` for the
call and restores it afterwards; the numpy backend uses ``np.random.default_rng(seed)``.
Either way the same scores always give the same interval.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np

BOOTSTRAP_REPS = 2_000
"""Resamples per interval (rliable's default for performance profiles; its default for
interval estimates, 50,000, costs about 35 s per table row on this project's CPU)."""
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95
TRIM = 0.25  # the interquartile mean drops a quarter of the runs at each end

Backend = Literal["rliable", "numpy"]


@dataclass(frozen=True)
class Interval:
    """A point estimate and its confidence interval."""

    point: float
    low: float
    high: float

    @property
    def width(self) -> float:
        return self.high - self.low


# --------------------------------------------------------------------------- backends


@lru_cache(maxsize=1)
def _rliable() -> tuple[Any, Any, str] | tuple[None, None, str]:
    """(library, metrics, description), or (None, None, why not) when rliable cannot load."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from rliable import library, metrics
    except ImportError:
        return None, None, "rliable is not installed (pip install -e '.[report]')"
    except Exception as err:  # e.g. arch 7.2 under pandas 3: a TypeError at import time
        return None, None, f"rliable failed to import ({type(err).__name__}: {err})"
    from importlib.metadata import PackageNotFoundError, version

    try:
        text = f"rliable {version('rliable')}"
    except PackageNotFoundError:
        text = "rliable"
    return library, metrics, text


def default_backend() -> Backend:
    """``rliable`` when it imports, else ``numpy``."""
    return "rliable" if _rliable()[0] is not None else "numpy"


def backend_text(backend: Backend | None = None) -> str:
    """How the statistics were computed, for the tables' and figures' notes."""
    backend = backend or default_backend()
    if backend == "rliable":
        return f"{_rliable()[2]} (metrics.aggregate_iqm, library.get_interval_estimates)"
    why = _rliable()[2] if _rliable()[0] is None else "--backend numpy"
    return f"etgl's numpy implementation of rliable's estimators ({why})"


@contextlib.contextmanager
def _global_seed(seed: int) -> Iterator[None]:
    """Seed numpy's global random state for rliable's bootstrap, then put it back."""
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # arch's RandomState notices
            yield
    finally:
        np.random.set_state(saved)


def _check_backend(backend: Backend | None) -> Backend:
    chosen = backend or default_backend()
    if chosen == "rliable" and _rliable()[0] is None:
        raise RuntimeError(_rliable()[2])
    if chosen not in ("rliable", "numpy"):
        raise ValueError(f"unknown statistics backend {chosen!r}")
    return chosen


# --------------------------------------------------------------------------- estimators


def iqm(values: Any) -> float:
    """The interquartile mean of ``values`` (flattened): scipy's ``trim_mean(x, 0.25)``."""
    x = np.sort(np.asarray(values, dtype=np.float64).reshape(-1))
    if x.size == 0:
        raise ValueError("iqm needs at least one value")
    cut = int(TRIM * x.size)
    return float(x[cut : x.size - cut].mean())


def _iqm_columns(scores: np.ndarray) -> np.ndarray:
    """IQM of every column over axis -2 (runs): [..., runs, columns] -> [..., columns]."""
    x = np.sort(scores, axis=-2)
    n = x.shape[-2]
    cut = int(TRIM * n)
    return x[..., cut : n - cut, :].mean(axis=-2)


def _as_matrix(scores: Any) -> np.ndarray:
    matrix = np.asarray(scores, dtype=np.float64)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    if matrix.ndim != 2 or matrix.shape[0] == 0 or matrix.shape[1] == 0:
        raise ValueError(f"scores must be a non-empty [runs, columns] matrix, got {matrix.shape}")
    if not np.isfinite(matrix).all():
        raise ValueError("scores must be finite (leave out the runs that lack a value)")
    return matrix


def iqm_intervals(
    scores: Any,
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
    backend: Backend | None = None,
) -> list[Interval]:
    """IQM over runs and its stratified bootstrap CI, per column of ``scores[run, column]``.

    One run gives a zero-width interval; so do equal scores (every resample is the same).
    """
    matrix = _as_matrix(scores)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    points = _iqm_columns(matrix)
    if matrix.shape[0] == 1:
        return [Interval(float(p), float(p), float(p)) for p in points]
    chosen = _check_backend(backend)
    if chosen == "rliable":
        library, _, _ = _rliable()
        import scipy.stats

        def column_iqm(x: np.ndarray) -> np.ndarray:
            return scipy.stats.trim_mean(x, proportiontocut=TRIM, axis=0)

        with _global_seed(seed):
            found, intervals = library.get_interval_estimates(
                {"scores": matrix},
                column_iqm,
                reps=reps,
                confidence_interval_size=confidence,
            )
        # rliable's own IQM must be ours (a check that the two backends are one estimator)
        assert np.allclose(found["scores"], points)
        low, high = np.asarray(intervals["scores"]).reshape(2, -1)
    else:
        low, high = _numpy_bootstrap(matrix, _iqm_columns, reps, seed, confidence)
    return [
        Interval(float(p), float(lo), float(hi))
        for p, lo, hi in zip(points, low, high, strict=True)
    ]


def _numpy_bootstrap(
    matrix: np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray],
    reps: int,
    seed: int,
    confidence: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The percentile interval of ``statistic`` ([..., runs, columns] -> [..., columns]) over
    ``reps`` resamples of the runs, drawn independently per column from ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    runs, columns = matrix.shape
    picks = rng.integers(0, runs, size=(reps, runs, columns))
    resampled = matrix[picks, np.arange(columns)]  # [reps, runs, columns]
    stats = statistic(resampled)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.percentile(stats, [100 * alpha, 100 * (1 - alpha)], axis=0)
    return low, high


def mean_intervals(
    scores: Any,
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> list[Interval]:
    """The mean over runs and its percentile bootstrap CI, per column of ``scores[run,
    column]``: the numpy backend's resampling of ``iqm_intervals`` with the mean as the
    statistic (so the same scores and seed always give the same interval, rliable installed
    or not). One run, or equal scores, give a zero-width interval."""
    matrix = _as_matrix(scores)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    points = matrix.mean(axis=0)
    if matrix.shape[0] == 1:
        return [Interval(float(p), float(p), float(p)) for p in points]
    low, high = _numpy_bootstrap(matrix, _mean_columns, reps, seed, confidence)
    return [
        Interval(float(p), float(lo), float(hi))
        for p, lo, hi in zip(points, low, high, strict=True)
    ]


def _mean_columns(scores: np.ndarray) -> np.ndarray:
    """The mean of every column over axis -2 (runs): [..., runs, columns] -> [..., columns]."""
    return scores.mean(axis=-2)


def probability_of_improvement(x: Any, y: Any) -> float:
    """P(X > Y): the share of pairs (x_i, y_j) with x_i > y_j, ties counting one half."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    b = np.asarray(y, dtype=np.float64).reshape(-1)
    if a.size == 0 or b.size == 0:
        raise ValueError("probability_of_improvement needs runs on both sides")
    return float(_poi(a[None, :], b[None, :])[0])


def _poi(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[reps, nx] vs [reps, ny] -> [reps] probabilities of improvement."""
    greater = (a[:, :, None] > b[:, None, :]).mean(axis=(1, 2))
    ties = (a[:, :, None] == b[:, None, :]).mean(axis=(1, 2))
    return greater + 0.5 * ties


def improvement_interval(
    x: Any,
    y: Any,
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
    backend: Backend | None = None,
) -> Interval:
    """P(X > Y) and its bootstrap CI (the runs of X and of Y resampled independently)."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    b = np.asarray(y, dtype=np.float64).reshape(-1)
    point = probability_of_improvement(a, b)
    if a.size == 1 and b.size == 1:
        return Interval(point, point, point)
    chosen = _check_backend(backend)
    if chosen == "rliable":
        library, metrics, _ = _rliable()

        def poi(scores_x: np.ndarray, scores_y: np.ndarray) -> np.ndarray:
            return np.array([metrics.probability_of_improvement(scores_x, scores_y)])

        with _global_seed(seed):
            found, intervals = library.get_interval_estimates(
                {"pair": [a[:, None], b[:, None]]},
                poi,
                reps=reps,
                confidence_interval_size=confidence,
            )
        assert np.isclose(float(np.asarray(found["pair"]).reshape(-1)[0]), point)
        low, high = (float(v) for v in np.asarray(intervals["pair"]).reshape(-1)[:2])
    else:
        rng = np.random.default_rng(seed)
        pa = a[rng.integers(0, a.size, size=(reps, a.size))]
        pb = b[rng.integers(0, b.size, size=(reps, b.size))]
        alpha = (1.0 - confidence) / 2.0
        low, high = (
            float(v) for v in np.percentile(_poi(pa, pb), [100 * alpha, 100 * (1 - alpha)])
        )
    return Interval(point, low, high)


def mean_std(values: Any) -> tuple[float, float]:
    """Mean and standard deviation over runs (numpy's, ddof 0), the thesis's statistic."""
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    return float(x.mean()), float(x.std())
