"""The report's glossy section: SSR on rough pixels against the glossy truth (issue 14, item 3).

For a view whose truth holds the glossy layers (:attr:`ssrtruth.buffers.Truth.has_glossy`),
the rough reflective pixels (roughness = GGX alpha > 0) are split into the
bins of :data:`ROUGHNESS_BINS`; in each, per variant, the mean absolute error
of the reflection layer against the glossy truth (linear radiance, channels
averaged, as the rest of the report), the truth's own standard error there,
the lobe's category shares (where the lobe's light really comes from), and
FLIP of the composite over the bin's pixels (with the perceptual metrics).
For a ``stochastic`` trace, the error is split into bias and noise: the
reflection of ``seeds`` traces with other seeds gives each pixel a mean and a
variance over seeds; ``bias^2`` is the mean squared difference of that mean
from the truth less what the seeds' and the truth's noise add to it,
``variance`` the mean variance over seeds, and the truth's own variance (its
squared standard error) is the part of one seed's error the reference's own
noise explains.

Pure numpy: arrays in, dataclasses out (the traces of other seeds are made
by the caller, :func:`ssrtruth.report.build_report`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .buffers import LOBE_CATEGORIES

__all__ = ["ROUGHNESS_BINS", "NOISE_SEEDS", "RoughnessBin", "NoiseSplit", "GlossyMetrics", "glossy_metrics",
           "noise_split", "bin_label"]

#: Upper edges of the roughness (GGX alpha) bins; a bin holds ``previous edge < alpha <= edge`` (the first
#: ``0 < alpha <= 0.05``), the last everything above 0.6.
ROUGHNESS_BINS = (0.05, 0.15, 0.3, 0.6, math.inf)
#: Traces (seeds 0 .. NOISE_SEEDS - 1 of ``glossy_seed`` offsets) in a stochastic trace's noise split.
NOISE_SEEDS = 4


def bin_label(low: float, high: float) -> str:
    """``"0.05-0.15"``, ``"> 0.6"``: how the report names a bin."""
    return f"> {low:g}" if math.isinf(high) else f"{low:g}-{high:g}"


@dataclass(frozen=True, kw_only=True)
class RoughnessBin:
    """One roughness bin of a method's glossy section.

    Attributes
    ----------
    low, high : float
        ``low < alpha <= high`` (``high`` inf for the last bin; JSON ``null``).
    pixels : int
    reflection_error : dict of str to float or None
        Variant -> mean absolute error of its reflection layer against the
        glossy truth (linear radiance); None without pixels.
    truth_stderr : float or None
        The glossy truth's mean standard error there (channels averaged).
    lobe_shares : dict of str to float or None
        Category (:data:`~ssrtruth.buffers.LOBE_CATEGORIES`) -> mean share of the lobe's samples.
    flip : float or None
        Mean FLIP of the chosen variant's composite over the bin's pixels
        (None without the perceptual metrics).
    """

    low: float
    high: float
    pixels: int
    reflection_error: dict
    truth_stderr: float | None
    lobe_shares: dict
    flip: float | None = None

    def to_dict(self) -> dict:
        return {"low": self.low, "high": None if math.isinf(self.high) else self.high, "label": bin_label(
            self.low, self.high), "pixels": self.pixels, "reflection_error": dict(self.reflection_error),
            "truth_stderr": self.truth_stderr, "lobe_shares": dict(self.lobe_shares), "flip": self.flip}

    @classmethod
    def from_dict(cls, data) -> "RoughnessBin":
        return cls(low=float(data["low"]), high=math.inf if data["high"] is None else float(data["high"]),
                   pixels=int(data["pixels"]), reflection_error=dict(data["reflection_error"]),
                   truth_stderr=data["truth_stderr"], lobe_shares=dict(data["lobe_shares"]), flip=data.get("flip"))


@dataclass(frozen=True, kw_only=True)
class NoiseSplit:
    """A stochastic trace's error on rough pixels, split into bias and noise over ``seeds`` seeds.

    Attributes
    ----------
    seeds : int
    variant : str
        The variant whose reflection layer was traced again.
    mean_squared_error : float
        Of one seed's reflection against the truth (the report's seed), per channel.
    bias_squared : float
        Mean over pixels and channels of ``(mean over seeds - truth)^2``, less
        what the seeds' and the truth's own noise put into it (its expectation
        is ``bias^2 + variance / seeds + truth_variance``), clipped at 0.
    variance : float
        Mean over pixels and channels of the variance over seeds (unbiased).
    truth_variance : float
        Mean of the truth's squared standard error: the reference's own noise.

    One seed's ``mean_squared_error`` is, in expectation, ``bias_squared +
    variance + truth_variance``.
    """

    seeds: int
    variant: str
    mean_squared_error: float
    bias_squared: float
    variance: float
    truth_variance: float

    def to_dict(self) -> dict:
        return {"seeds": self.seeds, "variant": self.variant, "mean_squared_error": self.mean_squared_error,
                "bias_squared": self.bias_squared, "variance": self.variance,
                "truth_variance": self.truth_variance}

    @classmethod
    def from_dict(cls, data) -> "NoiseSplit":
        return cls(**{k: data[k] for k in ("seeds", "variant", "mean_squared_error", "bias_squared", "variance",
                                          "truth_variance")})


@dataclass(frozen=True, kw_only=True)
class GlossyMetrics:
    """A method's glossy section of ``report.json`` (``methods[m]["glossy"]``).

    Attributes
    ----------
    pixels : int
        Rough reflective pixels.
    mode : str
        The trace's ``SSRParams.glossy``.
    bins : list of RoughnessBin
        Those with pixels, in :data:`ROUGHNESS_BINS` order.
    reflection_error : dict of str to float
        Variant -> over every rough pixel.
    noise : NoiseSplit or None
        For a ``stochastic`` trace.
    """

    pixels: int
    mode: str
    bins: list = field(default_factory=list)
    reflection_error: dict = field(default_factory=dict)
    noise: NoiseSplit | None = None

    def to_dict(self) -> dict:
        return {"pixels": self.pixels, "mode": self.mode, "bins": [b.to_dict() for b in self.bins],
                "reflection_error": dict(self.reflection_error),
                "noise": None if self.noise is None else self.noise.to_dict()}

    @classmethod
    def from_dict(cls, data) -> "GlossyMetrics":
        return cls(pixels=int(data["pixels"]), mode=str(data["mode"]),
                   bins=[RoughnessBin.from_dict(b) for b in data["bins"]],
                   reflection_error=dict(data["reflection_error"]),
                   noise=None if data.get("noise") is None else NoiseSplit.from_dict(data["noise"]))


def _mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a.astype(np.float64) - b.astype(np.float64))))


def glossy_metrics(gbuffer, truth, reflections: dict, *, mode: str = "none", flip_map: np.ndarray | None = None,
                   noise: NoiseSplit | None = None) -> GlossyMetrics | None:
    """The glossy section of one method.

    Parameters
    ----------
    gbuffer : GBuffer
        Its ``reflective`` and ``roughness``.
    truth : Truth
        With the glossy layers (else None is returned).
    reflections : dict of str to (H, W, 3) array
        Variant -> its reflection layer (:attr:`ssrtruth.fallback.Resolved.reflection`).
    mode : str
        The trace's glossy mode, recorded.
    flip_map : (H, W) array, optional
        Per-pixel FLIP of the chosen variant's composite against the truth's.
    noise : NoiseSplit, optional

    Returns
    -------
    GlossyMetrics or None
        None where the truth has no glossy layers or the view no rough pixel.
    """
    if not getattr(truth, "has_glossy", False):
        return None
    # float32 as stored (and as the cut-off compares it): float32(0.05) is above 0.05 in float64.
    roughness = np.asarray(gbuffer.roughness, dtype=np.float32)
    rough = np.asarray(gbuffer.reflective, dtype=bool) & (roughness > 0)
    total = int(rough.sum())
    if total == 0:
        return None
    reference = np.asarray(truth.glossy)
    stderr = np.asarray(truth.glossy_stderr, dtype=np.float64)
    shares = np.asarray(truth.lobe_shares, dtype=np.float64)
    bins, low = [], 0.0
    for high in ROUGHNESS_BINS:
        chosen = rough & (roughness > np.float32(low)) & (roughness <= np.float32(high))
        count = int(chosen.sum())
        if count:
            finite = np.isfinite(stderr[chosen]).all(axis=-1)
            bins.append(RoughnessBin(
                low=low, high=high, pixels=count,
                reflection_error={v: _mean_abs(np.asarray(r)[chosen], reference[chosen]) for v, r in
                                  reflections.items()},
                truth_stderr=float(stderr[chosen][finite].mean()) if finite.any() else None,
                lobe_shares={c: float(shares[chosen][:, i].mean()) for i, c in enumerate(LOBE_CATEGORIES)},
                flip=None if flip_map is None else float(np.asarray(flip_map, dtype=np.float64)[chosen].mean())))
        low = high
    return GlossyMetrics(pixels=total, mode=str(mode), bins=bins,
                         reflection_error={v: _mean_abs(np.asarray(r)[rough], reference[rough])
                                           for v, r in reflections.items()},
                         noise=noise)


def noise_split(gbuffer, truth, seeded: list, *, variant: str) -> NoiseSplit | None:
    """Bias and noise of a stochastic trace's ``variant`` reflection over ``seeded`` layers
    ((H, W, 3) each, one per seed, the report's own first), on the rough pixels; None with fewer than
    two seeds, without the glossy truth, or without rough pixels."""
    if len(seeded) < 2 or not getattr(truth, "has_glossy", False):
        return None
    rough = np.asarray(gbuffer.reflective, dtype=bool) & (np.asarray(gbuffer.roughness) > 0)
    if not rough.any():
        return None
    reference = np.asarray(truth.glossy, dtype=np.float64)[rough]
    stack = np.stack([np.asarray(layer, dtype=np.float64)[rough] for layer in seeded])
    stderr = np.asarray(truth.glossy_stderr, dtype=np.float64)[rough]
    variance = float(np.mean(stack.var(axis=0, ddof=1)))
    truth_variance = float(np.nanmean(stderr ** 2))
    of_mean = float(np.mean((stack.mean(axis=0) - reference) ** 2))
    return NoiseSplit(seeds=len(seeded), variant=variant,
                      mean_squared_error=float(np.mean((stack[0] - reference) ** 2)),
                      bias_squared=max(0.0, of_mean - variance / len(seeded) - truth_variance),
                      variance=variance, truth_variance=truth_variance)
