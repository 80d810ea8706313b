"""PNG plots of a recorded run (``read_log`` output) that a person can read: units, legends, titles.

Each ``plot_xxx(tables, path)`` writes one PNG and returns the :class:`matplotlib.figure.Figure`
(built without pyplot, so nothing needs closing and no display is used). Time is shown from the
start of the log.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy.spatial.transform import Rotation

from powersteer.config import Config
from powersteer.record import TOPIC_COMMAND, TOPIC_ROBOT_STATE, TOPIC_TRUTH, TOPIC_WRIST_RAW

__all__ = ["plot_forces", "plot_velocity", "plot_contact_force"]

_AXES = ("x", "y", "z")


def _need(tables: Mapping[str, Any], topic: str, what: str) -> Any:
    tb = tables.get(topic)
    if tb is None or len(tb) == 0:
        raise ValueError(f"{what}: the log has no {topic} messages (topics present: {sorted(tables)})")
    return tb


def _t0(tables: Mapping[str, Any]) -> float:
    starts = [float(tb.t[0]) for tb in tables.values() if len(tb)]
    return min(starts) if starts else 0.0


def save_png(fig: Figure, path: str | Path) -> Figure:
    """Write ``fig`` as a 110 dpi PNG to ``path`` (its folder must exist); returns ``fig``."""
    p = Path(path)
    if not p.parent.is_dir():
        raise ValueError(f"plot: directory {p.parent} does not exist; create it first")
    fig.savefig(p, format="png", dpi=110)
    return fig


def write_png(fig: Figure, path: str | Path) -> Path:
    """Lay out a pyplot figure, write it with :func:`save_png` and close it; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    save_png(fig, path)
    plt.close(fig)
    return Path(path)


def plot_forces(tables: Mapping[str, Any], path: str | Path, config: Config | None = None) -> Figure:
    """Hand force per base axis: raw wrist reading vs filtered vs true (twin) hand force.

    The raw reading is the wrist sensor's force rotated into the base frame with the home rotation
    (``frames.wrist_zyx_rad``) minus its mean over the first ``bias.samples`` samples (the seed's
    rebias, SPEC §3.1); it still holds gravity changes and the probe's reaction when in contact.
    """
    cfg = config if config is not None else Config()
    cmd = _need(tables, TOPIC_COMMAND, "plot_forces")
    t0 = _t0(tables)
    fig = Figure(figsize=(10, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    raw = tables.get(TOPIC_WRIST_RAW)
    raw_base = None
    if raw is not None and len(raw):
        base_R_sensor = Rotation.from_euler("ZYX", cfg.frames.wrist_zyx_rad).as_matrix()
        f = np.asarray(raw["wrench_sensor"], float)[:, :3] @ base_R_sensor.T
        raw_base = f - f[: cfg.bias.samples].mean(axis=0)
    truth = tables.get(TOPIC_TRUTH)
    for j, ax in enumerate(axes):
        if raw_base is not None:
            ax.plot(raw.t - t0, raw_base[:, j], color="0.65", lw=0.6, label="raw, rebiased (base frame)")
        ax.plot(
            cmd.t - t0,
            np.asarray(cmd["hand_wrench_base"], float)[:, j],
            color="C0",
            lw=1.2,
            label="filtered, compensated",
        )
        if truth is not None and len(truth) and "hand_wrench_base" in truth:
            ax.plot(
                truth.t - t0,
                np.asarray(truth["hand_wrench_base"], float)[:, j],
                color="C3",
                lw=1.0,
                ls="--",
                label="true hand force (twin)",
            )
        ax.set_ylabel(f"F{_AXES[j]} base (N)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("Hand force: raw vs filtered vs true")
    return save_png(fig, path)


def plot_velocity(tables: Mapping[str, Any], path: str | Path) -> Figure:
    """Commanded vs measured TCP linear velocity per base axis, and the speed |v| in mm/s."""
    cmd = _need(tables, TOPIC_COMMAND, "plot_velocity")
    st = _need(tables, TOPIC_ROBOT_STATE, "plot_velocity")
    t0 = _t0(tables)
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    vc = np.asarray(cmd["twist"], float)[:, :3]
    vm = np.asarray(st["tcp_twist"], float)[:, :3]
    for j in range(3):
        ax1.plot(cmd.t - t0, vc[:, j] * 1e3, color=f"C{j}", lw=1.2, label=f"v{_AXES[j]} commanded")
        ax1.plot(st.t - t0, vm[:, j] * 1e3, color=f"C{j}", lw=0.9, ls="--", label=f"v{_AXES[j]} measured")
    ax1.set_ylabel("TCP velocity, base (mm/s)")
    ax1.set_title("TCP linear velocity: commanded vs measured")
    ax1.legend(loc="upper right", fontsize=8, ncol=3)
    ax1.grid(True, alpha=0.3)
    ax2.plot(cmd.t - t0, np.linalg.norm(vc, axis=1) * 1e3, color="C0", lw=1.2, label="|v| commanded")
    ax2.plot(st.t - t0, np.linalg.norm(vm, axis=1) * 1e3, color="C3", lw=0.9, ls="--", label="|v| measured")
    ax2.set_ylabel("speed (mm/s)")
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper right", fontsize=8)
    ax2.grid(True, alpha=0.3)
    return save_png(fig, path)


def plot_contact_force(tables: Mapping[str, Any], path: str | Path, config: Config | None = None) -> Figure:
    """Probe contact force |F_probe| (filtered, and true in the twin) with the contact and lift-off
    thresholds (``analysis.contact_force_n`` / ``lift_off_force_n``); shaded where the fixture is on."""
    cfg = config if config is not None else Config()
    cmd = _need(tables, TOPIC_COMMAND, "plot_contact_force")
    t0 = _t0(tables)
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax = fig.subplots(1, 1)
    tc = cmd.t - t0
    ax.plot(
        tc,
        np.linalg.norm(np.asarray(cmd["probe_force_base"], float), axis=1),
        color="C0",
        lw=1.2,
        label="|F probe| filtered",
    )
    truth = tables.get(TOPIC_TRUTH)
    if truth is not None and len(truth) and "probe_force_base" in truth:
        ax.plot(
            truth.t - t0,
            np.linalg.norm(np.asarray(truth["probe_force_base"], float), axis=1),
            color="C3",
            lw=0.9,
            ls="--",
            label="|F probe| true (twin)",
        )
    ax.axhline(cfg.analysis.contact_force_n, color="k", lw=0.8, ls=":", label="contact threshold")
    ax.axhline(cfg.analysis.lift_off_force_n, color="0.4", lw=0.8, ls="-.", label="lift-off threshold")
    if "fixture_active" in cmd:
        on = np.asarray(cmd["fixture_active"], dtype=bool)
        if on.any():
            ax.fill_between(
                tc,
                0,
                1,
                where=on,
                transform=ax.get_xaxis_transform(),
                color="C2",
                alpha=0.12,
                label="contact fixture active",
            )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("contact force (N)")
    ax.set_title("Probe contact force")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return save_png(fig, path)
