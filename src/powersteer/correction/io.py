"""Saved corrections: plain-array ``.npz`` files (never pickle; loaded with ``allow_pickle=False``).

:func:`attach_probe_correction` gives a controller the correction named by ``probe_correction.file``:
the controller then applies it to every probe reading in the sensor frame (``Controller.ingest_probe``).
With ``probe_correction.online.enabled`` a linear correction is wrapped in its online re-fit (the file
keeps the batch fit's normalised inverse Gram matrix for the re-fit's initial covariance), which the
controller feeds from the wrist sensor while the hand is off the tool. With
``probe_correction.match_probe_filter`` the probe filter is rebuilt with the correction's output noise
as its measurement noise (the correction amplifies the sensor noise: a filter tuned for the raw sensor
would pass it on, and the hand-force estimate downstream would carry it).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from powersteer.config import Config
from powersteer.core.probe_correction import (
    HysteresisFeatures,
    LinearHysteresisCorrection,
    MisoNetworkCorrection,
    OnlineProbeCorrection,
)

__all__ = ["FORMAT", "attach_probe_correction", "load_correction", "probe_filter_measurement_std", "save_correction"]

FORMAT = "powersteer.probe_correction/1"

_NET_KEYS = ("w1", "b1", "w2", "b2", "x_min", "x_max", "y_min", "y_max")


def save_correction(corr: Any, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write a network or linear-hysteresis correction (an online one is saved with its newest fit).

    A :class:`~powersteer.correction.linear.LinearFit` is saved with its inverse Gram matrix, so that the
    file can start an online re-fit; the correction's output noise is saved when known."""
    from powersteer.correction.linear import LinearFit

    p = Path(path)
    if p.suffix != ".npz":
        raise ValueError(f"{p}: corrections are saved as .npz; give a file name ending in .npz")
    arrays: dict[str, np.ndarray] = {"format": np.array(FORMAT), "meta": np.array(json.dumps(meta or {}))}
    if isinstance(corr, LinearFit):
        arrays["gram_inv"] = np.asarray(corr.gram_inv, dtype=float)
        if corr.penalty is not None:
            arrays["penalty"] = np.asarray(corr.penalty, dtype=float)
        corr = corr.correction
    if isinstance(corr, OnlineProbeCorrection):
        corr = corr.base
    if getattr(corr, "output_noise_std_n", None) is not None:
        arrays["output_noise_std_n"] = np.asarray(corr.output_noise_std_n, dtype=float)
    if isinstance(corr, MisoNetworkCorrection):
        arrays["kind"] = np.array("network")
        for k in _NET_KEYS:
            arrays[k] = np.asarray(getattr(corr, k))
    elif isinstance(corr, LinearHysteresisCorrection):
        f = corr.features
        if corr.output_hold_n is not None:
            arrays["output_hold_n"] = np.asarray(corr.output_hold_n, dtype=float)
            arrays["output_snap"] = np.array(corr.output_snap)
            arrays["output_follow"] = np.array(corr.output_follow)
        arrays.update(kind=np.array("linear_hysteresis"), theta=corr.theta, scale=corr.scale,
                      lags=np.array(f.lags), play_widths_n=f.play_widths_n, cubic=np.array(f.cubic),
                      cubic_scale_n=np.array(f.cubic_scale_n))
    else:
        raise ValueError(f"save_correction: cannot save a {type(corr).__name__}")
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez(p, **arrays)
    return p


def load_correction(path: str | Path) -> MisoNetworkCorrection | LinearHysteresisCorrection:
    """Read a correction written by :func:`save_correction`."""
    return _load(path)[0]


def _load(path: str | Path) -> tuple[MisoNetworkCorrection | LinearHysteresisCorrection, np.ndarray | None,
                                     np.ndarray | None]:
    """The correction and, when saved, its fit's inverse Gram matrix and noise penalty."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"probe_correction.file = {str(p)!r}: no such file (write one with "
                         "'powersteer probe-correction fit', or set probe_correction.file = \"\")")
    try:
        with np.load(p, allow_pickle=False) as z:
            fmt = str(z["format"]) if "format" in z.files else ""
            if fmt != FORMAT:
                raise ValueError(f"{p}: not a probe-correction file (format {fmt!r}, expected {FORMAT!r})")
            kind = str(z["kind"])
            noise = z["output_noise_std_n"] if "output_noise_std_n" in z.files else None
            gram_inv = z["gram_inv"] if "gram_inv" in z.files else None
            penalty = z["penalty"] if "penalty" in z.files else None
            if kind == "network":
                return MisoNetworkCorrection(*(z[k] for k in _NET_KEYS), output_noise_std_n=noise), None, None
            if kind == "linear_hysteresis":
                feats = HysteresisFeatures(int(z["lags"]), z["play_widths_n"], bool(z["cubic"]),
                                           float(z["cubic_scale_n"]))
                play = z["output_hold_n"] if "output_hold_n" in z.files else None
                snap = float(z["output_snap"]) if "output_snap" in z.files else 1.0
                follow = float(z["output_follow"]) if "output_follow" in z.files else 0.0
                corr = LinearHysteresisCorrection(feats, z["theta"], z["scale"], noise, play, snap, follow)
                if gram_inv is not None and gram_inv.shape != (feats.size, feats.size):
                    raise ValueError(f"{p}: gram_inv has shape {gram_inv.shape}, expected ({feats.size}, {feats.size})")
                if penalty is not None and penalty.shape != (feats.size, feats.size):
                    raise ValueError(f"{p}: penalty has shape {penalty.shape}, expected ({feats.size}, {feats.size})")
                return corr, gram_inv, penalty
            raise ValueError(f"{p}: unknown correction kind {kind!r}")
    except (OSError, KeyError) as exc:
        raise ValueError(f"{p}: unreadable probe-correction file ({exc})") from None


def probe_filter_measurement_std(cfg: Config, corr: Any) -> tuple[float, float, float]:
    """The probe filter's measurement noise (base frame, N) for readings corrected by ``corr``.

    The larger of ``filter.probe_force.measurement_std`` and the correction's output noise; the output
    noise is given per sensor axis and taken isotropically (its largest axis), so that it holds at any
    orientation of the probe."""
    base = tuple(float(v) for v in cfg.filter.probe_force.measurement_std)
    noise = getattr(corr, "output_noise_std_n", None)
    if not cfg.probe_correction.match_probe_filter or noise is None:
        return base
    m = float(np.max(noise))
    return tuple(max(b, m) for b in base)


def attach_probe_correction(controller: Any, cfg: Config) -> Any | None:
    """Load ``cfg.probe_correction.file`` (if set) into ``controller.probe_correction``; return it.

    ``probe_correction.online.enabled``: the linear correction is wrapped in its online re-fit (see
    :class:`~powersteer.core.probe_correction.OnlineProbeCorrection`), started from the file's fit.
    ``probe_correction.match_probe_filter``: the controller's probe filter is rebuilt with
    :func:`probe_filter_measurement_std`.
    """
    from powersteer.core.filters import make_filter
    from powersteer.correction.linear import LinearFit, online

    pc = cfg.probe_correction
    f = pc.file
    if not f:
        return None
    corr, gram_inv, penalty = _load(f)
    if pc.online.enabled:
        if not isinstance(corr, LinearHysteresisCorrection):
            raise ValueError(f"probe_correction.online.enabled: {f} holds the seed's networks, which cannot be "
                             "re-fitted online; fit a linear_hysteresis correction or set online.enabled = false")
        if gram_inv is None:
            raise ValueError(f"probe_correction.online.enabled: {f} was saved without its fit's inverse Gram "
                             "matrix (the re-fit's initial covariance); re-fit it with 'powersteer "
                             "probe-correction fit', or set online.enabled = false")
        corr = online(LinearFit(corr, gram_inv, penalty), pc.linear)
    controller.probe_correction = corr
    std = probe_filter_measurement_std(cfg, corr)
    if std != tuple(float(v) for v in cfg.filter.probe_force.measurement_std):
        fc = cfg.filter.model_copy(update={"probe_force": cfg.filter.probe_force.model_copy(
            update={"measurement_std": std})})
        controller.probe_filter = make_filter(fc, "probe_force", cfg.sensors.probe_rate_hz)
    return corr
