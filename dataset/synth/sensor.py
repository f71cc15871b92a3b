"""Sensor parameters, per-pixel state, and the events that do not come from the scene (noise, hot pixels).

* Contrast thresholds: ``C_on ~ N(threshold_on, sigma)`` and ``C_off ~ N(threshold_off, sigma)`` per pixel,
  clipped at ``C_MIN`` (log-intensity units), drawn once per scene.
* Background activity: a Poisson process per pixel with rate ``noise_hz`` (events / px / s) times a per-pixel
  log-normal factor (some pixels are leakier than others), ON with probability ``noise_on_fraction``. The
  events are independent of the pixel's reference (they are sprinkled after the pixel model, label 0).
* Refractory period: ``refractory_us`` for every pixel, or with ``refractory_sigma_us > 0`` drawn per pixel from
  ``N(refractory_us, refractory_sigma_us)`` clipped at 0 (:func:`refractory_map`, its own random stream).
* Hot pixels: ``hot_pixels_per_mpx`` per megapixel, each firing as a Poisson process at a rate drawn
  log-uniformly from ``hot_hz``, with its own polarity bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset.events import Events

C_MIN = 0.05


@dataclass(frozen=True)
class SensorConfig:
    """Pixel model parameters.

    Attributes:
        threshold_on, threshold_off: mean ON / OFF contrast thresholds (log intensity).
        threshold_sigma: pixel-to-pixel standard deviation of the thresholds.
        refractory_us: refractory period, us.
        noise_hz: background activity rate per pixel, events / s.
        noise_on_fraction: share of ON events in the background activity.
        hot_pixels_per_mpx: hot pixels per 10^6 pixels.
        hot_hz: (low, high) firing-rate range of a hot pixel, events / s (log-uniform).
        log_eps: offset in ``L = log(I + log_eps)`` (dark pixels respond less).
        refractory_sigma_us: pixel-to-pixel standard deviation of the refractory period, us (0: all equal).
    """

    threshold_on: float = 0.25
    threshold_off: float = 0.25
    threshold_sigma: float = 0.03
    refractory_us: int = 100
    noise_hz: float = 0.1
    noise_on_fraction: float = 0.55
    hot_pixels_per_mpx: float = 25.0
    hot_hz: tuple[float, float] = (20.0, 400.0)
    log_eps: float = 0.02
    refractory_sigma_us: float = 0.0


def thresholds(rng: np.random.Generator, cfg: SensorConfig, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    con = rng.normal(cfg.threshold_on, cfg.threshold_sigma, (height, width))
    coff = rng.normal(cfg.threshold_off, cfg.threshold_sigma, (height, width))
    return (np.maximum(con, C_MIN).astype(np.float32), np.maximum(coff, C_MIN).astype(np.float32))


def refractory_map(rng: np.random.Generator | None, cfg: SensorConfig, width: int, height: int) -> np.ndarray:
    """int64 (H, W) refractory period per pixel, us; ``rng`` is drawn only when ``refractory_sigma_us > 0``."""
    if cfg.refractory_sigma_us <= 0 or rng is None:
        return np.full((height, width), int(cfg.refractory_us), np.int64)
    r = rng.normal(float(cfg.refractory_us), float(cfg.refractory_sigma_us), (height, width))
    return np.maximum(np.round(r), 0).astype(np.int64)


class Noise:
    """Background activity and hot pixels; ``events(rng, t0, t1)`` draws those of ``[t0, t1)`` us."""

    def __init__(self, rng: np.random.Generator, cfg: SensorConfig, width: int, height: int, scale: float) -> None:
        self.width = width
        n = width * height
        self.rate = cfg.noise_hz * scale
        self.on_fraction = cfg.noise_on_fraction
        leak = rng.lognormal(0.0, 0.6, n)
        self.cum = np.cumsum(leak / leak.mean())  # expected rate of pixel i: rate * (cum[i] - cum[i-1])
        n_hot = int(round(cfg.hot_pixels_per_mpx * n / 1e6))
        self.hot_idx = rng.choice(n, size=n_hot, replace=False).astype(np.int64) if n_hot else np.zeros(0, np.int64)
        lo, hi = np.log(cfg.hot_hz[0]), np.log(cfg.hot_hz[1])
        self.hot_rate = np.exp(rng.uniform(lo, hi, n_hot))
        self.hot_on = rng.uniform(0.2, 0.8, n_hot)

    def events(self, rng: np.random.Generator, t0: int, t1: int) -> Events:
        T = (t1 - t0) / 1e6
        k = rng.poisson(self.rate * self.cum[-1] * T) if self.rate > 0 else 0
        idx = np.searchsorted(self.cum, rng.random(k) * self.cum[-1], side="right")
        idx = np.minimum(idx, self.cum.size - 1)
        p = rng.random(k) < self.on_fraction
        counts = rng.poisson(self.hot_rate * T) if self.hot_idx.size else np.zeros(0, np.int64)
        hidx = np.repeat(self.hot_idx, counts)
        hp = rng.random(hidx.size) < np.repeat(self.hot_on, counts)
        idx = np.concatenate((idx, hidx))
        t = t0 + rng.integers(0, t1 - t0, idx.size)
        p = np.concatenate((p, hp))
        return Events.from_arrays(idx % self.width, idx // self.width, t, p)
