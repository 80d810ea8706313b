"""The seed's evaluation figures (SPEC §5, seed Figs. 18–21), reproduced from twin runs.

:func:`make_figures` runs the seed's configuration (``configs/seed.toml``: the 9-state Kalman filter and the
deadband law) on the twin at the seed's noise level (``twin.wrist.noise_std``, chosen to give the seed's
static max |noise|) with the Robotiq wire latency (``evaluation.figure_wrist_latency_s``), and draws:

* Fig. 18 — static noise, raw vs Kalman-filtered, per axis (seed: max |noise| 1.15/1.06/0.31 N raw,
  0.58/0.48/0.12 N filtered);
* Fig. 19 — Kalman vs the 5th-order 5 Hz Butterworth: static noise and the hand force in circles (seed: the
  Kalman filter was better, the Butterworth much laggier);
* Fig. 20 — moving in circles: filtered vs true and raw hand force, with the lag (seed: ~10 ms);
* Fig. 21 — linear (deadband) vs sigmoid law: v(F) curves and the commanded velocity in circles (seed: the
  sigmoid undershoots the linear law and is non-linear near 0 m/s).

Each figure carries the measured numbers beside the seed's; :func:`seed_shape` computes the numbers only.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from powersteer.config import Config, apply_overrides, config_from_dict
from powersteer.record import TOPIC_COMMAND, TOPIC_TRUTH, TOPIC_WRIST_COMPENSATED, TOPIC_WRIST_RAW

__all__ = ["SEED_NUMBERS", "seed_config", "seed_shape", "make_figures"]

#: the seed report's numbers (SPEC §3.4)
SEED_NUMBERS = {
    "static_raw_max_n": (1.15, 1.06, 0.31),
    "static_kf_max_n": (0.58, 0.48, 0.12),
    "circles_lag_ms": 10.0,
}


def seed_config(base: Config | None = None) -> Config:
    """The seed preset (``configs/seed.toml``) over ``base``'s other settings, with the figure latency."""
    import tomllib

    from powersteer.analysis.bench import PRESETS_DIR

    base = base if base is not None else Config()
    data = base.model_dump(mode="json")
    preset = tomllib.loads((PRESETS_DIR / "seed.toml").read_text())

    def merge(a: dict, b: dict) -> None:
        for k, v in b.items():
            if isinstance(v, dict) and isinstance(a.get(k), dict):
                merge(a[k], v)
            else:
                a[k] = v

    merge(data, preset)
    apply_overrides(data, [f"twin.wrist.latency_s={base.evaluation.figure_wrist_latency_s!r}",
                           f"bias.samples={base.evaluation.bias_samples}"])
    return config_from_dict(data, "seed preset for the figures")


def _run(args: tuple[dict, str, int, str]) -> dict[str, Any]:
    """Run one scenario; return the arrays the figures need (picklable)."""
    from scipy.spatial.transform import Rotation

    from powersteer.record import read_log
    from powersteer.session.twin import run_twin

    data, scenario, seed, keep = args
    cfg = config_from_dict(data, "figure run")
    tmp = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="powersteer-fig-"))
    try:
        run_twin(cfg, scenario, seed=seed, out_dir=tmp, plots=False, snapshot=False, record=True)
        log = read_log(tmp / "log.mcap")
    finally:
        if not keep:
            shutil.rmtree(tmp, ignore_errors=True)
    tr, cmd, wr, wc = log[TOPIC_TRUTH], log[TOPIC_COMMAND], log[TOPIC_WRIST_RAW], log[TOPIC_WRIST_COMPENSATED]
    seg = np.asarray(tr["segment"])
    t0 = float(np.asarray(tr.t)[int(np.argmax(seg != "held"))])
    R = Rotation.from_euler("ZYX", cfg.frames.wrist_zyx_rad).as_matrix()
    return {
        "t0": t0,
        "truth_t": np.asarray(tr.t), "truth_f": np.asarray(tr["hand_wrench_base"])[:, :3],
        "cmd_t": np.asarray(cmd.t), "cmd_f": np.asarray(cmd["hand_wrench_base"])[:, :3],
        "cmd_v": np.asarray(cmd["twist"])[:, :3],
        "raw_t": np.asarray(wr.t), "raw_f": np.asarray(wr["wrench_sensor"])[:, :3] @ R.T,
        "comp_t": np.asarray(wc.t), "comp_f": np.asarray(wc["hand_wrench_base"])[:, :3],
        "settle_s": cfg.analysis.window_settle_s, "max_lag_s": cfg.analysis.max_lag_s,
    }


def _numbers(static: dict[str, Any], circles: dict[str, Any]) -> dict[str, Any]:
    from powersteer.analysis.metrics import static_noise, xcorr_lag

    t0 = static["t0"] + static["settle_s"]
    raw = static["raw_f"][static["raw_t"] >= t0]
    filt = static["cmd_f"][static["cmd_t"] >= t0]
    c = circles
    sel_tr = c["truth_t"] >= c["t0"]
    sel_cmd = c["cmd_t"] >= c["t0"]
    sel_comp = c["comp_t"] >= c["t0"]
    lag_truth = xcorr_lag(c["truth_t"][sel_tr], c["truth_f"][sel_tr, :2], c["cmd_t"][sel_cmd],
                          c["cmd_f"][sel_cmd, :2], c["max_lag_s"])
    lag_raw = xcorr_lag(c["comp_t"][sel_comp], c["comp_f"][sel_comp, :2], c["cmd_t"][sel_cmd],
                        c["cmd_f"][sel_cmd, :2], c["max_lag_s"])
    sensor = xcorr_lag(c["truth_t"][sel_tr], c["truth_f"][sel_tr, :2], c["comp_t"][sel_comp],
                       c["comp_f"][sel_comp, :2], c["max_lag_s"])
    return {
        "static_raw_max_n": static_noise(raw).max_abs.tolist(),
        "static_filtered_max_n": static_noise(filt).max_abs.tolist(),
        "lag_vs_truth_ms": lag_truth * 1e3,
        "lag_vs_raw_ms": lag_raw * 1e3,
        "sensor_path_ms": sensor * 1e3,
    }


def _jobs(cfg: Config, seed: int) -> dict[str, tuple[dict, str, int, str]]:
    seed_d = cfg.model_dump(mode="json")
    bw = apply_overrides(cfg.model_dump(mode="json"), ["filter.kind=butterworth"])
    sig = apply_overrides(cfg.model_dump(mode="json"), ["law.kind=sigmoid"])
    return {
        "kf_static": (seed_d, "static", seed, ""), "kf_circles": (seed_d, "circles", seed, ""),
        "bw_static": (bw, "static", seed, ""), "bw_circles": (bw, "circles", seed, ""),
        "sig_circles": (sig, "circles", seed, ""),
    }


def _run_all(jobs: dict[str, tuple], workers: int) -> dict[str, dict[str, Any]]:
    names = list(jobs)
    if workers <= 1:
        return {n: _run(jobs[n]) for n in names}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return dict(zip(names, pool.map(_run, [jobs[n] for n in names]), strict=True))


def seed_shape(base: Config | None = None, *, seed: int = 0, workers: int | None = None) -> dict[str, Any]:
    """The seed's headline numbers on the twin: static max |noise| raw and filtered and the circles lag,
    for the seed's Kalman filter ("kalman") and the 5th-order 5 Hz Butterworth ("butterworth")."""
    cfg = seed_config(base)
    jobs = _jobs(cfg, seed)
    del jobs["sig_circles"]
    runs = _run_all(jobs, workers or cfg.evaluation.workers)
    return {"kalman": _numbers(runs["kf_static"], runs["kf_circles"]),
            "butterworth": _numbers(runs["bw_static"], runs["bw_circles"])}


def make_figures(out_dir: str | Path, base: Config | None = None, *, seed: int = 0,
                 workers: int | None = None) -> dict[str, Any]:
    """Run the twin and write fig18_static_noise.png, fig19_kalman_vs_butterworth.png, fig20_circles_lag.png,
    fig21_linear_vs_sigmoid.png, figures.json and figures.md into ``out_dir``; return the numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from powersteer.analysis.bench import force_for_speed, law_speed
    from powersteer.analysis.plots import write_png

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = seed_config(base)
    runs = _run_all(_jobs(cfg, seed), workers or cfg.evaluation.workers)
    kf = _numbers(runs["kf_static"], runs["kf_circles"])
    bw = _numbers(runs["bw_static"], runs["bw_circles"])
    sn = SEED_NUMBERS
    paths = []

    # ---- Fig. 18: static noise raw vs KF
    s = runs["kf_static"]
    fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for a, ax in enumerate("xyz"):
        mr = s["raw_t"] >= s["t0"]
        mc = s["cmd_t"] >= s["t0"]
        axs[a].plot(s["raw_t"][mr] - s["t0"], s["raw_f"][mr, a] - s["raw_f"][mr, a].mean(), lw=0.5,
                    color="0.6", label="raw")
        axs[a].plot(s["cmd_t"][mc] - s["t0"], s["cmd_f"][mc, a] - s["cmd_f"][mc, a].mean(), lw=0.8,
                    color="tab:blue", label="Kalman (seed)")
        axs[a].set_ylabel(f"F{ax} (N)")
        axs[a].set_title(f"{ax}: max |noise| raw {kf['static_raw_max_n'][a]:.2f} N -> KF "
                         f"{kf['static_filtered_max_n'][a]:.2f} N   (seed: {sn['static_raw_max_n'][a]:.2f} -> "
                         f"{sn['static_kf_max_n'][a]:.2f} N)", fontsize=9)
    axs[0].legend(fontsize=8, loc="upper right")
    axs[-1].set_xlabel("time (s), hands off at the home pose")
    fig.suptitle("Fig. 18 reproduced: static noise, raw vs Kalman-filtered hand force (base frame)")
    paths.append(write_png(fig, out / "fig18_static_noise.png"))

    # ---- Fig. 19: KF vs Butterworth
    c_kf, c_bw = runs["kf_circles"], runs["bw_circles"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7))
    s_bw = runs["bw_static"]
    mk, mb = s["cmd_t"] >= s["t0"], s_bw["cmd_t"] >= s_bw["t0"]
    a1.plot(s["cmd_t"][mk] - s["t0"], s["cmd_f"][mk, 0] - s["cmd_f"][mk, 0].mean(), lw=0.8, label="Kalman")
    a1.plot(s_bw["cmd_t"][mb] - s_bw["t0"], s_bw["cmd_f"][mb, 0] - s_bw["cmd_f"][mb, 0].mean(), lw=0.8,
            label="Butterworth 5th order 5 Hz")
    a1.set_title(f"static Fx: max |noise| KF {kf['static_filtered_max_n'][0]:.2f} N, Butterworth "
                 f"{bw['static_filtered_max_n'][0]:.2f} N", fontsize=9)
    a1.set_ylabel("Fx (N)")
    a1.legend(fontsize=8)
    mt = (c_kf["truth_t"] >= c_kf["t0"])
    a2.plot(c_kf["truth_t"][mt] - c_kf["t0"], c_kf["truth_f"][mt, 0], color="k", lw=1.2, label="true hand force")
    for c, lab, nums in ((c_kf, "Kalman", kf), (c_bw, "Butterworth", bw)):
        m = c["cmd_t"] >= c["t0"]
        a2.plot(c["cmd_t"][m] - c["t0"], c["cmd_f"][m, 0], lw=0.9, label=f"{lab}: lag {nums['lag_vs_truth_ms']:.0f} ms")
    a2.set_xlabel("time (s), 5 cm circles at 0.5 Hz")
    a2.set_ylabel("Fx (N)")
    a2.legend(fontsize=8)
    a2.set_title("circles: the Butterworth is an order of magnitude laggier (seed: 'much laggier')", fontsize=9)
    fig.suptitle("Fig. 19 reproduced: Kalman filter vs Butterworth")
    paths.append(write_png(fig, out / "fig19_kalman_vs_butterworth.png"))

    # ---- Fig. 20: circles with lag
    fig, axs = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    c = c_kf
    for a, ax in enumerate("xy"):
        mt, mc, mr = c["truth_t"] >= c["t0"], c["cmd_t"] >= c["t0"], c["comp_t"] >= c["t0"]
        axs[a].plot(c["comp_t"][mr] - c["t0"], c["comp_f"][mr, a], lw=0.5, color="0.6", label="raw (compensated)")
        axs[a].plot(c["truth_t"][mt] - c["t0"], c["truth_f"][mt, a], lw=1.2, color="k", label="true")
        axs[a].plot(c["cmd_t"][mc] - c["t0"], c["cmd_f"][mc, a], lw=0.9, color="tab:blue", label="Kalman (seed)")
        axs[a].set_ylabel(f"F{ax} (N)")
    axs[0].legend(fontsize=8, loc="upper right")
    axs[0].set_title(f"lag behind the true force {kf['lag_vs_truth_ms']:.1f} ms (sensor path "
                     f"{kf['sensor_path_ms']:.1f} ms, filter vs raw {kf['lag_vs_raw_ms']:.1f} ms); seed: ~10 ms",
                     fontsize=9)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 20 reproduced: filtered hand force while moving in circles")
    paths.append(write_png(fig, out / "fig20_circles_lag.png"))

    # ---- Fig. 21: linear vs sigmoid
    sig_cfg = apply_overrides(cfg.model_dump(mode="json"), ["law.kind=sigmoid"])
    sig_law = config_from_dict(sig_cfg, "sigmoid").law
    F = np.linspace(-15, 15, 301)
    v_lin = np.array([law_speed(cfg.law, f) for f in F])
    v_sig = np.array([law_speed(sig_law, f) for f in F])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    a1.plot(F, v_lin * 1e3, label="linear with deadband (seed eq. 10)")
    a1.plot(F, v_sig * 1e3, label="sigmoid (Finocchi-style)")
    a1.set_xlabel("hand force Fx (N)")
    a1.set_ylabel("commanded vx (mm/s)")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8)
    f05 = {lab: force_for_speed(law, 0.05) for lab, law in (("linear", cfg.law), ("sigmoid", sig_law))}
    a1.set_title(f"force for 50 mm/s: linear {f05['linear']:.2f} N, sigmoid {f05['sigmoid']:.2f} N", fontsize=9)
    cs = runs["sig_circles"]
    for c, lab in ((c_kf, "linear"), (cs, "sigmoid")):
        m = c["cmd_t"] >= c["t0"]
        a2.plot(c["cmd_t"][m] - c["t0"], c["cmd_v"][m, 0] * 1e3, lw=0.9, label=lab)
    a2.set_xlabel("time (s), circles")
    a2.set_ylabel("commanded vx (mm/s)")
    a2.legend(fontsize=8)
    a2.set_title("the sigmoid undershoots the linear law and flattens near 0 m/s (seed Fig. 21)", fontsize=9)
    fig.suptitle("Fig. 21 reproduced: linear vs sigmoid admittance")
    paths.append(write_png(fig, out / "fig21_linear_vs_sigmoid.png"))

    numbers = {"kalman": kf, "butterworth": bw, "seed": {k: list(v) if isinstance(v, tuple) else v
                                                        for k, v in sn.items()},
               "force_for_50_mm_s_n": f05, "wrist_latency_s": cfg.twin.wrist.latency_s, "seed_index": seed}
    (out / "figures.json").write_text(json.dumps(numbers, indent=1) + "\n")
    (out / "figures.md").write_text(figures_markdown(numbers))
    numbers["paths"] = [str(p) for p in paths]
    return numbers


def figures_markdown(n: dict[str, Any]) -> str:
    kf, bw, sd = n["kalman"], n["butterworth"], n["seed"]

    def v3(x: list[float]) -> str:
        return " / ".join(f"{a:.2f}" for a in x)

    return "\n".join([
        "# The seed's figures, reproduced on the twin",
        "",
        "Seed configuration (`configs/seed.toml`), the twin's seed-level sensor noise, wrist latency "
        f"{1e3 * n['wrist_latency_s']:.0f} ms (the Robotiq frame's wire time). Written by `powersteer figures`.",
        "",
        "| quantity | seed report | twin, seed Kalman | twin, Butterworth 5th order 5 Hz |",
        "|---|---|---|---|",
        f"| static max \\|noise\\| raw x/y/z (N) | {v3(sd['static_raw_max_n'])} | {v3(kf['static_raw_max_n'])} | "
        f"{v3(bw['static_raw_max_n'])} |",
        f"| static max \\|noise\\| filtered x/y/z (N) | {v3(sd['static_kf_max_n'])} | "
        f"{v3(kf['static_filtered_max_n'])} | {v3(bw['static_filtered_max_n'])} |",
        f"| reduction x/y/z | "
        f"{v3([a / b for a, b in zip(sd['static_raw_max_n'], sd['static_kf_max_n'], strict=True)])} | "
        f"{v3([a / b for a, b in zip(kf['static_raw_max_n'], kf['static_filtered_max_n'], strict=True)])} | "
        f"{v3([a / b for a, b in zip(bw['static_raw_max_n'], bw['static_filtered_max_n'], strict=True)])} |",
        f"| circles lag behind the true force (ms) | ~{sd['circles_lag_ms']:.0f} | {kf['lag_vs_truth_ms']:.1f} | "
        f"{bw['lag_vs_truth_ms']:.1f} |",
        f"| of which the sensor path (ms) | — | {kf['sensor_path_ms']:.1f} | {bw['sensor_path_ms']:.1f} |",
        f"| filtered vs raw (ms) | — | {kf['lag_vs_raw_ms']:.1f} | {bw['lag_vs_raw_ms']:.1f} |",
        f"| force for 50 mm/s, linear / sigmoid (N) | — | {n['force_for_50_mm_s_n']['linear']:.2f} / "
        f"{n['force_for_50_mm_s_n']['sigmoid']:.2f} | |",
        "",
        "Figures: `fig18_static_noise.png`, `fig19_kalman_vs_butterworth.png`, `fig20_circles_lag.png`, "
        "`fig21_linear_vs_sigmoid.png`.",
        "",
    ])
