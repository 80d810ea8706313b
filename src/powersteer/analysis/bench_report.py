"""The comparison bench's outputs: the ranked table (:func:`markdown_table`), ``bench.md``, the CSV and JSON files
and the plots (:func:`write_outputs`) of a :class:`~powersteer.analysis.bench.BenchResult`."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from powersteer.analysis.bench import BenchResult
from powersteer.config import EvaluationConfig
from powersteer.session.summary import json_default

__all__ = ["markdown_table", "write_outputs", "as_json", "bench_markdown", "json_default"]


def _f(v: Any, nd: int = 2) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "—"
        return f"{v:.{nd}f}"
    return str(v)


def _mark(s: Mapping[str, Any], key: str, text: str) -> str:
    return text if s["met"][key] else f"*{text}*"


def markdown_table(res: BenchResult, ev: EvaluationConfig, top: int | None = None) -> str:
    hdr = ("| rank | configuration | targets met | score | noise reduction (min axis) | filtered static max "
           "x/y/z (N) | circles lag (ms) | coast (mm) | back-motion (mm/s) | palpation lift-offs | stable up "
           "to (N/m) | contact σ (N) | pose jitter (µm / mrad) | SPARC circles | gain peak (at Hz) |")
    sep = "|" + "|".join(["---"] * (hdr.count("|") - 1)) + "|"
    lines = [hdr, sep]
    for s in res.ranking[: top or len(res.ranking)]:
        k = s["stable_stiffness_n_per_m"]
        stable_text = "≥ " + _f(k, 0) if k and k >= max(ev.stiffness_grid_n_per_m) else _f(k, 0)
        lines.append(
            f"| {s['rank']} | {s['config']} | {s['targets_met']}/5 | {s['score']:.2f} | "
            f"{_mark(s, 'noise_reduction', _f(s['noise_reduction']) + '×')} | "
            f"{_f(s['noise_filt_max_x_n'])}/{_f(s['noise_filt_max_y_n'])}/{_f(s['noise_filt_max_z_n'])} | "
            f"{_mark(s, 'phase_lag_ms', _f(s['phase_lag_ms'], 1))} | {_mark(s, 'coast_mm', _f(s['coast_mm']))} | "
            f"{_f(s['back_speed_mm_s'], 1)} | {_mark(s, 'lift_offs', _f(s['lift_offs']))} | "
            f"{_mark(s, 'stable_stiffness_n_per_m', stable_text)} | "
            f"{_f(s['contact_std_n'], 3)} | {_f(s['jitter_pos_rms_um'], 1)} / {_f(s['jitter_ang_rms_mrad'], 3)} | "
            f"{_f(s['sparc_circles'])} | {_f(s['gain_peak'])} ({_f(s['gain_peak_hz'], 1)}) |"
        )
    return "\n".join(lines)


def _write_csv(path: Path, keys: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> Path:
    """One CSV row per mapping, the columns ``keys`` (a missing key: an empty cell)."""
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(keys))
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})
    return path


def write_outputs(res: BenchResult, out: str | Path, ev: EvaluationConfig, plots: bool = True) -> list[Path]:
    """bench.md (ranked table, targets, Pareto front), bench_rows.csv (every run), bench_configs.csv (one line
    per configuration), bench.json, and plots (Pareto scatter, filter responses, stiffness sweep)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    keys: list[str] = []
    for r in res.rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    paths.append(_write_csv(out / "bench_rows.csv", keys, res.rows))
    ckeys = [k for k in res.ranking[0] if k not in ("met", "terms")]
    paths.append(_write_csv(out / "bench_configs.csv", ckeys, res.ranking))
    p = out / "bench.json"
    p.write_text(json.dumps(as_json(res), indent=1, default=json_default) + "\n")
    paths.append(p)
    p = out / "bench.md"
    p.write_text(bench_markdown(res, ev))
    paths.append(p)
    if plots:
        paths.extend(_plots(res, out, ev))
    return paths


def as_json(res: BenchResult) -> dict[str, Any]:
    return {"rows": res.rows, "ranking": res.ranking, "pareto": res.pareto, "filters": res.filters,
            "quick": res.quick, "wall_s": round(res.wall_s, 1), "settings": res.settings}


def bench_markdown(res: BenchResult, ev: EvaluationConfig) -> str:
    st = res.settings
    met_all = [s["config"] for s in res.ranking if s["targets_met"] == 5]
    lines = [
        "# powersteer bench" + (" (quick)" if res.quick else ""),
        "",
        f"{len(res.ranking)} configurations × scenarios {', '.join(st['scenarios'])} × {st['seeds']} seed(s)"
        + (f"; stiffness sweep {', '.join(f'{k:g}' for k in ev.stiffness_grid_n_per_m)} N/m" if st["sweep"]
           else "; stability from the stiff-grip runs only") + f"; rebias with {st['bias_samples']} samples; "
        f"release from {st['release_force_n']:g} N; {len(res.rows)} twin runs in {res.wall_s:.0f} s.",
        "",
        "Targets (worst over seeds; *italic* = missed): static noise reduction (raw / filtered max |noise|, the "
        f"smallest of x, y, z) ≥ {ev.target_noise_reduction:g}×; |lag| of the filtered behind the true hand "
        f"force in circles ≤ {ev.target_phase_lag_ms:g} ms; coast ≤ {ev.target_coast_mm:g} mm after a "
        f"{ev.release_force_n:g} N release; {ev.target_lift_offs} lift-offs in palpation; stable at "
        f"{ev.target_stiffness_n_per_m:g} N/m (last {ev.stable_settle_s:g} s of stiff-grip within "
        f"{ev.stable_ptp_n:g} N peak-to-peak, no fault).",
        "",
        "Score = Σ w·clip(term, −" + f"{ev.term_clip:g}" + ", 1) with log2(reduction/target), 1 − |lag|/target, "
        "1 − coast/target, −lift-offs, log2(stable stiffness/target); ranked by targets met, then score.",
        "",
        markdown_table(res, ev),
        "",
        "Configurations meeting every target: " + (", ".join(met_all) if met_all else "none") + ".",
        "",
        "Pareto front (no other configuration better on all five numbers): " + ", ".join(res.pareto) + ".",
        "",
    ]
    return "\n".join(lines)


def _plots(res: BenchResult, out: Path, ev: EvaluationConfig) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from powersteer.analysis.plots import write_png

    paths = []
    # Pareto: noise reduction vs |lag|
    fig, ax = plt.subplots(figsize=(8, 6))
    for s in res.ranking:
        if s["noise_reduction"] is None or s["phase_lag_ms"] is None:
            continue
        ok = s["targets_met"] == 5
        ax.scatter(abs(s["phase_lag_ms"]), s["noise_reduction"], c="tab:green" if ok else
                   ("tab:orange" if s["config"] in res.pareto else "tab:gray"), s=30)
        if s["config"] in res.pareto or s["rank"] <= 5 or "seed" in s["config"]:
            ax.annotate(s["config"], (abs(s["phase_lag_ms"]), s["noise_reduction"]), fontsize=7)
    ax.axvline(ev.target_phase_lag_ms, color="k", ls="--", lw=0.8)
    ax.axhline(ev.target_noise_reduction, color="k", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("|lag| in circles (ms)")
    ax.set_ylabel("static noise reduction, min axis (×)")
    ax.set_title("bench: green = all targets, orange = Pareto front")
    paths.append(write_png(fig, out / "pareto.png"))
    # filter responses (one per filter kind, from the first configuration with that kind)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    done = set()
    for s in res.ranking:
        fn = res.filters[s["config"]]
        key = (s["filter"], json.dumps(fn["gain"][:3]))
        if key in done:
            continue
        done.add(key)
        a1.semilogx(fn["freqs_hz"], fn["gain"], label=s["config"] if "/" not in s["config"] else s["filter"])
        a2.semilogx(fn["freqs_hz"], fn["group_delay_ms"])
    a1.axhline(1.0, color="k", lw=0.5)
    a1.set_ylabel("gain")
    a1.legend(fontsize=7)
    a2.set_ylabel("group delay (ms)")
    a2.set_xlabel("frequency (Hz)")
    a2.set_ylim(-60, 200)
    fig.suptitle("filter responses (streaming code, 100 Hz, wrist-force channel)")
    paths.append(write_png(fig, out / "filter_response.png"))
    # stiffness sweep
    sweep = [r for r in res.rows if r["scenario"] == "stiffness-sweep"]
    if sweep:
        fig, ax = plt.subplots(figsize=(8, 5))
        for s in res.ranking[:8] + [x for x in res.ranking if "seed" in x["config"]]:
            rr = sorted((r for r in sweep if r["config"] == s["config"]), key=lambda r: r["stiffness_n_per_m"])
            ax.loglog([r["stiffness_n_per_m"] for r in rr], [max(r["settle_ptp_n"], 1e-3) for r in rr], "o-",
                      label=s["config"], ms=3)
        ax.axhline(ev.stable_ptp_n, color="k", ls="--", lw=0.8)
        ax.set_xlabel("hand stiffness (N/m)")
        ax.set_ylabel(f"hand-force peak-to-peak, last {ev.stable_settle_s:g} s (N)")
        ax.legend(fontsize=6)
        paths.append(write_png(fig, out / "stiffness_sweep.png"))
    return paths
