"""Figs. 3–4, the report and the ``slungload analyze`` CLI of the paper's stability analysis
(:mod:`slungload_gym.analysis`). matplotlib is imported lazily, only inside the plotting
functions."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slungload_gym import dynamics
from slungload_gym.analysis.attitude_gain import (
    RK4_REAL_STABILITY_LIMIT,
    critical_attitude_gain,
    sampled_attitude_gain_set,
)
from slungload_gym.analysis.linearization import (
    AXES,
    attitude_gain_pencil,
    chain_polynomials,
    check_attitude_gain,
    closed_loop_jacobian,
    make_controller,
)
from slungload_gym.analysis.routh import routh_first_column, routh_sign_changes
from slungload_gym.cli import argument_error, make_output_dir
from slungload_gym.control import PaperGains
from slungload_gym.dynamics import SlungLoadParams

__all__ = ["plot_root_locus_k_theta", "plot_root_locus_attitude_gain", "analyze", "main"]

# ---------------------------------------------------------------------------------------------
# Figures 3 and 4
# ---------------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _upper_half(roots: np.ndarray) -> np.ndarray:
    return roots[roots.imag >= -1e-12]


def _save_figure(fig: Any, plt: Any, out_dir: str | Path, filename: str) -> Path:
    fig.tight_layout()
    path = Path(out_dir) / filename
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_root_locus_k_theta(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                            k_theta_range: tuple[float, float] = (-10.0, 4.0), num: int = 141,
                            out_dir: str | Path = "docs/figures",
                            filename: str = "fig3_root_locus_k_theta.png") -> Path:
    """Fig. 3: roots of the no-lag horizontal chain for a sweep of k_θ ((14) sign, E4).

    The roots come from the Jacobian's x chain. Conjugates are omitted (as in the paper); the
    value ``gains.k_theta`` and the stability boundary k_θ = (g/L)(m/M) (E5) are marked.
    """
    plt = _pyplot()
    from dataclasses import replace

    lo, hi = map(float, k_theta_range)
    if not lo < hi or num < 2:
        raise ValueError(f"k_theta_range must be increasing and num ≥ 2, got {k_theta_range!r}, {num!r}")
    sweep = np.linspace(lo, hi, int(num))
    fig, ax = plt.subplots(figsize=(7.5, 5.5), dpi=130)
    points = []
    for kt in sweep:
        roots = _upper_half(np.roots(chain_polynomials(params, replace(gains, k_theta=float(kt)))["x"]))
        points.extend((r.real, r.imag, kt) for r in roots)
    pts = np.array(points)
    sc = ax.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], cmap="viridis", s=9)
    fig.colorbar(sc, ax=ax, label=r"$k_\theta$ [s$^{-2}$]  (sign of (14) as printed)")
    boundary = params.g / params.L * params.m / params.M
    for kt, style, label in ((gains.k_theta, dict(marker="*", s=160, c="red"), f"$k_\\theta$ = {gains.k_theta:g} (Sec. VII)"),
                             (0.0, dict(marker="s", s=50, c="black"), r"$k_\theta$ = 0"),
                             (boundary, dict(marker="X", s=80, c="orange"),
                              f"$k_\\theta$ = (g/L)(m/M) = {boundary:.3f} (boundary, E5)")):
        if lo <= kt <= hi:
            roots = _upper_half(np.roots(chain_polynomials(params, replace(gains, k_theta=float(kt)))["x"]))
            ax.scatter(roots.real, roots.imag, edgecolors="k", linewidths=0.6, zorder=3, label=label, **style)
    ax.axvline(0.0, color="gray", lw=1.0, ls="--")
    ax.set_xlabel(r"Re $s$ [s$^{-1}$]")
    ax.set_ylabel(r"Im $s$ [s$^{-1}$]")
    ax.set_title("Fig. 3: roots of the horizontal chain (no attitude lag)\n"
                 rf"$k_\theta\in[{lo:g},{hi:g}]$, $k_p$={gains.kp_h:g}, $k_v$={gains.kv_h:g}, "
                 f"M={params.M:g}, m={params.m:g}, L={params.L:g}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return _save_figure(fig, plt, out_dir, filename)


def plot_root_locus_attitude_gain(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                                  k_theta_values: Sequence[float] = (0.0, -2.0, -5.0, 2.0),
                                  gain_range: tuple[float, float] = (0.1, 10.0), num: int = 200,
                                  dt: float | None = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                                  out_dir: str | Path = "docs/figures",
                                  filename: str = "fig4_root_locus_attitude_gain.png") -> Path:
    """Fig. 4: roots of the horizontal quintic for k̄ ∈ gain_range (log sweep), a few k_θ.

    Top: roots from the Jacobian's x chain (its exact affine dependence on k̄); each edge of
    :func:`critical_attitude_gain` inside the sweep is marked with its roots on the imaginary axis.
    Bottom: for each k_θ, the stable k̄ set of the continuous loop (:func:`critical_attitude_gain`)
    and, unless ``dt`` is None, of the sampled loop with the force held over ``dt``
    (:func:`sampled_attitude_gain_set`, over its whole scan).
    """
    plt = _pyplot()
    from dataclasses import replace

    lo, hi = map(float, gain_range)
    if not 0.0 < lo < hi or num < 2:
        raise ValueError(f"gain_range must satisfy 0 < lo < hi and num ≥ 2, got {gain_range!r}, {num!r}")
    sweep = np.geomspace(lo, hi, int(num))
    fig, (ax, bars) = plt.subplots(2, 1, figsize=(8.0, 8.4), dpi=130, gridspec_kw=dict(height_ratios=(3.0, 1.35)))
    markers = ["o", "^", "s", "D", "v", "P"]
    cmaps = ["Blues", "Oranges", "Greens", "Purples", "Reds", "Greys"]
    handles, notes = [], []
    bar_right = hi
    for i, kt in enumerate(k_theta_values):
        g_i = replace(gains, k_theta=float(kt))
        alpha, beta = attitude_gain_pencil(params, g_i)["x"]
        pts = np.array([(r.real, r.imag, k) for k in sweep for r in _upper_half(np.roots(alpha + k * beta))])
        cmap = plt.get_cmap(cmaps[i % len(cmaps)])
        marker = markers[i % len(markers)]
        ax.scatter(pts[:, 0], pts[:, 1], c=np.log10(pts[:, 2]), cmap=cmap, vmin=np.log10(lo) - 0.6,
                   vmax=np.log10(hi), s=7, marker=marker)
        handles.append(ax.scatter([], [], color=cmap(0.75), marker=marker, s=30, label=rf"$k_\theta$ = {kt:g}"))
        window = critical_attitude_gain(params, g_i)
        note = window_note(kt, window.intervals)
        for edge in (window.lower, window.upper):
            if math.isfinite(edge) and lo <= edge <= hi:
                roots = _upper_half(np.roots(alpha + edge * beta))
                crossing = roots[np.argmin(np.abs(roots.real))]
                ax.scatter([crossing.real], [crossing.imag], marker="*", s=190, color=cmap(0.75), edgecolors="red",
                           linewidths=1.2, zorder=4)
        row = len(k_theta_values) - 1 - i
        sampled = None
        if dt is not None:
            sampled = sampled_attitude_gain_set(params, g_i, dt=dt, substeps=substeps)
            bar_right = max(bar_right, sampled.scan_range[1])
            note += "; sampled: " + (" ∪ ".join(
                f"({a:.3f}, {b:.4g}{' (scan end)' if sampled.stable_at_scan_end and j == len(sampled.intervals) - 1 else ''})"
                for j, (a, b) in enumerate(sampled.intervals)) if sampled.intervals else "none")
        notes.append(note)
        for a, b in merged_intervals(window.intervals):
            bars.plot([a, min(b, 1e6)], [row + 0.15] * 2, color=cmap(0.45), lw=5, solid_capstyle="butt")
        if sampled is not None:
            for a, b in sampled.intervals:
                bars.plot([a, b], [row - 0.15] * 2, color=cmap(0.9), lw=5, solid_capstyle="butt")
    ax.axvline(0.0, color="gray", lw=1.0, ls="--")
    handles.append(ax.scatter([], [], marker="*", s=120, color="white", edgecolors="red", label=r"critical $\bar k$"))
    ax.text(0.02, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=7, va="bottom",
            bbox=dict(boxstyle="round", facecolor="white", alpha=0.85))
    ax.set_xlabel(r"Re $s$ [s$^{-1}$]")
    ax.set_ylabel(r"Im $s$ [s$^{-1}$]")
    ax.set_title("Fig. 4: roots of the horizontal chain with attitude lag (21)\n"
                 rf"$\bar k\in[{lo:g},{hi:g}]$ s$^{{-1}}$ (light → dark = slow → fast), stars: critical $\bar k$",
                 fontsize=10)
    ax.set_xlim(left=max(ax.get_xlim()[0], -6.0))
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc="upper left", fontsize=8)
    bars.set_xscale("log")
    bars.set_xlim(lo, bar_right)
    bars.set_ylim(-0.6, len(k_theta_values) - 0.4)
    bars.set_yticks(range(len(k_theta_values)))
    bars.set_yticklabels([rf"$k_\theta$ = {kt:g}" for kt in reversed(k_theta_values)], fontsize=8)
    bars.set_xlabel(r"attitude gain $\bar k$ [s$^{-1}$]")
    bars.grid(True, axis="x", which="both", alpha=0.3)
    bar_handles = [bars.plot([], [], color="0.6", lw=5, label="continuous loop: all Re λ < 0 (bar to the edge: → ∞)")[0]]
    if dt is not None:
        bar_handles.append(bars.plot([], [], color="0.15", lw=5,
                                     label=f"sampled loop (dt = {dt:g} s, {substeps} RK4 substeps): spectral radius < 1")[0])
        rk4 = RK4_REAL_STABILITY_LIMIT * substeps / dt
        bar_handles.append(bars.axvline(rk4, color="red", lw=1.0, ls=":",
                                        label=rf"RK4 limit 2.785·substeps/dt = {rk4:.4g} s$^{{-1}}$"))
        bars.set_title(rf"stable sets in $\bar k$ (sampled loop scanned over $\bar k\in$[{sampled.scan_range[0]:g}, "
                       rf"{sampled.scan_range[1]:.4g}] s$^{{-1}}$)", fontsize=9)
    else:
        bars.set_title(r"stable sets in $\bar k$", fontsize=9)
    bars.legend(handles=bar_handles, loc="lower right", fontsize=7)
    return _save_figure(fig, plt, out_dir, filename)


def merged_intervals(intervals: Sequence[tuple[float, float]], rel: float = 1e-6) -> list[tuple[float, float]]:
    """``intervals`` (sorted, disjoint) with the gaps narrower than ``rel`` × the edge joined: at
    k_θ = 0 :func:`critical_attitude_gain` returns (0.6363636364, 0.6363636632) ∪ (0.6363636632, ∞),
    split at one point where a root touches the imaginary axis, which a 3-digit legend showed as an
    empty interval "(0.636, 0.636)". For display only; the analysis keeps the exact edges."""
    out: list[list[float]] = []
    for a, b in intervals:
        if out and a - out[-1][1] <= rel * max(abs(a), 1e-300):
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([float(a), float(b)])
    return [(a, b) for a, b in out]


def window_note(k_theta: float, intervals: Sequence[tuple[float, float]]) -> str:
    """Fig. 4's legend line for one k_θ: its stable set of k̄ (continuous loop), merged for display."""
    if not intervals:
        return rf"$k_\theta$ = {k_theta:g}: unstable for every $\bar k$"
    return rf"$k_\theta$ = {k_theta:g}: stable for " + " ∪ ".join(
        rf"$\bar k\in$({a:.3f}, {'∞' if math.isinf(b) else f'{b:.3f}'})" for a, b in merged_intervals(intervals))


# ---------------------------------------------------------------------------------------------
# Report and CLI (`slungload analyze`)
# ---------------------------------------------------------------------------------------------


def _complex_list(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in np.asarray(values, dtype=complex)]


def analyze(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
            attitude_gain: float = 10.0, *, nominal: SlungLoadParams | None = None,
            dt: float | None = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS) -> dict[str, Any]:
    """Everything `slungload analyze` prints, as a JSON-ready dict (``dt=None`` skips the sampled loop)."""
    controller = make_controller(params, gains, nominal, None)
    report: dict[str, Any] = {
        "params": {f.name: getattr(params, f.name) for f in fields(params)},
        "gains": {f.name: getattr(gains, f.name) for f in fields(gains)},
        "nominal_load_mass": controller.load_mass,
        "pendulum_frequency_squared": params.pendulum_frequency_squared,
    }
    for label, k in (("no_lag", None), ("lag", attitude_gain)):
        jac = closed_loop_jacobian(params, gains, k, controller=controller)
        lam = np.linalg.eigvals(jac)
        lam = lam[np.lexsort((-lam.imag, -lam.real))]
        polys = chain_polynomials(jacobian=jac)
        report[label] = {
            "attitude_gain": k,
            "eigenvalues": _complex_list(lam),
            "max_real_part": float(lam.real.max()),
            "stable": bool(np.all(lam.real < 0.0)),
            "chain_polynomials": {a: polys[a].tolist() for a in AXES},
            "chain_roots": {a: _complex_list(np.roots(polys[a])) for a in AXES},
            "routh_first_column": {a: routh_first_column(polys[a]).tolist() for a in AXES},
            "routh_sign_changes": {a: routh_sign_changes(polys[a]) for a in AXES},
        }
    window = critical_attitude_gain(params, gains, controller=controller)
    report["attitude_gain_window"] = window.as_dict()
    if dt is not None:
        stable = sampled_attitude_gain_set(params, gains, dt=dt, substeps=substeps, controller=controller)
        report["sampled_data"] = {"dt": dt, "substeps": substeps,
                                  "critical_attitude_gain": None if stable.is_empty else stable.lower,
                                  "stable_set": stable.as_dict()}
    report["no_lag_k_theta_bound"] = params.g / params.L * params.m / params.M
    return report


def _format_poly(coeffs: Sequence[float]) -> str:
    n = len(coeffs) - 1
    terms = []
    for i, c in enumerate(coeffs):
        power = n - i
        var = "" if power == 0 else ("s" if power == 1 else f"s^{power}")
        terms.append(f"{c:+.6g}{('·' + var) if var else ''}")
    return " ".join(terms)


def _print_report(report: dict[str, Any], out=None) -> None:
    out = sys.stdout if out is None else out
    p = report["params"]
    print(f"slungload analyze — M={p['quad_mass']} kg, m={p['load_mass']} kg, L={p['cable_length']} m, "
          f"g={p['gravity']} m/s² (controller m̂={report['nominal_load_mass']} kg)", file=out)
    print("gains: " + ", ".join(f"{k}={v:g}" for k, v in report["gains"].items()), file=out)
    for label, title in (("no_lag", "Without attitude lag (16), state (z, ξ), 11×11"),
                         ("lag", f"With attitude lag (21), k̄ = {report['lag']['attitude_gain']:g} s⁻¹, "
                                 "state (z, φ̄, θ̄, ξ), 13×13")):
        sec = report[label]
        print(f"\n== {title}: {'STABLE' if sec['stable'] else 'UNSTABLE'} (max Re λ = {sec['max_real_part']:+.6f})",
              file=out)
        print("eigenvalues: " + ", ".join(f"{re:+.4f}{im:+.4f}j" for re, im in sec["eigenvalues"]), file=out)
        for axis in AXES:
            print(f"  {axis} chain: {_format_poly(sec['chain_polynomials'][axis])}", file=out)
            print("     roots: " + ", ".join(f"{re:+.4f}{im:+.4f}j" for re, im in sec["chain_roots"][axis]), file=out)
            print("     Routh first column: [" + ", ".join(f"{v:.6g}" for v in sec["routh_first_column"][axis])
                  + f"]  ({sec['routh_sign_changes'][axis]} sign changes)", file=out)
    w = report["attitude_gain_window"]
    print("\n== Critical attitude gain (exact, from the quintic; E7)", file=out)
    if not w["intervals"]:
        print("  no attitude gain k̄ > 0 stabilizes this closed loop"
              + ("" if w["z_chain_stable"] else " (z chain unstable: need k_i,z < k_p,z·k_v,z)"), file=out)
    else:
        shown = merged_intervals([(float(a), float(b)) for a, b in w["intervals"]])  # "inf" strings too
        print("  stable for k̄ ∈ " + " ∪ ".join(f"({a:.6g}, {b:.6g})" for a, b in shown) + " s⁻¹", file=out)
    sd = report.get("sampled_data")
    if sd is not None:
        st = sd["stable_set"]
        scan_lo, scan_hi = st["scan_range"]
        parts = []
        for i, (a, b) in enumerate(st["intervals"]):
            left = f"≤ {a:.6g} (start of scan)" if i == 0 and st["stable_at_scan_start"] else f"{a:.6g}"
            last = i == len(st["intervals"]) - 1
            right = f"≥ {b:.6g} (end of scan)" if last and st["stable_at_scan_end"] else f"{b:.6g}"
            parts.append(f"({left}, {right})")
        head = f"  sampled loop (force held over dt = {sd['dt']:g} s, {sd['substeps']} RK4 substeps): "
        print(head + ("stable for k̄ ∈ " + " ∪ ".join(parts) + " s⁻¹" if parts else "unstable for every scanned k̄"),
              file=out)
        print(f"    (spectral radius < 1; scanned k̄ ∈ [{scan_lo:g}, {scan_hi:g}] s⁻¹ on {st['num']} log-spaced "
              f"points, edges by brentq; RK4 stops resolving r at k̄ = 2.785·substeps/dt = "
              f"{RK4_REAL_STABILITY_LIMIT * sd['substeps'] / sd['dt']:.6g} s⁻¹)", file=out)
    print(f"  (27) corrected, necessary only: k̄ > (k_p,h − k_θ)/k_v,h = {w['necessary_lower']:.6g} s⁻¹", file=out)
    print(f"  no-lag horizontal stability needs k_θ < (g/L)(m/M) = {report['no_lag_k_theta_bound']:.6g} s⁻² (E5)",
          file=out)


def _build_parser(prog: str = "slungload analyze") -> argparse.ArgumentParser:
    from slungload_gym.cli import HelpFormatter, output_dir

    parser = argparse.ArgumentParser(
        prog=prog, formatter_class=HelpFormatter,
        description="Linearization, chain polynomials, Routh tables and the critical attitude gain of the "
                    "paper's closed loop, computed from the package's dynamics and controller.")
    defaults = PaperGains()
    for f in fields(PaperGains):
        parser.add_argument("--" + f.name.replace("_", "-"), type=float, default=getattr(defaults, f.name),
                            help=f"PaperGains.{f.name}")
    p_defaults = SlungLoadParams()
    for f in fields(SlungLoadParams):
        parser.add_argument("--" + f.name.replace("_", "-"), type=float, default=getattr(p_defaults, f.name),
                            help=f"SlungLoadParams.{f.name}")
    parser.add_argument("--nominal-load-mass", type=float, default=None,
                        help="load mass the controller assumes (default: the true one)")
    parser.add_argument("--attitude-gain", type=float, default=10.0,
                        help="k̄ of (21) for the lag section [1/s]")
    parser.add_argument("--dt", type=float, default=0.02,
                        help="control period of the sampled-data check [s] (the env's); 0 skips it")
    parser.add_argument("--substeps", type=int, default=dynamics.DEFAULT_SUBSTEPS, help="RK4 substeps per period (as the env)")
    parser.add_argument("--out", type=output_dir, default="outputs/analysis", help="output directory")
    parser.add_argument("--no-plots", action="store_true", help="skip the root-locus PNGs")
    return parser


def _as_flag_error(error: ValueError) -> str:
    """A ValueError of the parameter classes, said with the flag: ``PaperGains.k_theta must be finite``
    becomes ``argument --k-theta: must be finite`` (and ``attitude_gain must ...`` ``argument --attitude-gain: ...``)."""
    import re

    text = str(error)
    known = {f.name for f in fields(PaperGains)} | {f.name for f in fields(SlungLoadParams)} | {"attitude_gain"}
    found = re.match(r"^(?:PaperGains\.|SlungLoadParams\.)?([a-z_]+)\b[: ]*(.*)$", text, re.S)
    if found and found.group(1) in known:
        rest = re.sub(r"\b(?:PaperGains|SlungLoadParams)\.([a-z_]+)", lambda m: "--" + m.group(1).replace("_", "-"),
                      found.group(2))
        return f"argument --{found.group(1).replace('_', '-')}: {rest}"
    return re.sub(r"\b(?:PaperGains|SlungLoadParams)\.([a-z_]+)", lambda m: "--" + m.group(1).replace("_", "-"), text)


def main(argv: Sequence[str] | None = None, prog: str = "slungload analyze") -> int:
    """`slungload analyze`: print the analysis, write analysis.json and the Fig. 3/4 PNGs.

    Returns 0 on success, 2 on bad input (message on stderr naming the problem) or when the
    plots need matplotlib and it is missing (analysis.json is still written).
    """
    parser = _build_parser(prog)
    args = parser.parse_args(argv)
    try:
        gains = PaperGains(**{f.name: getattr(args, f.name) for f in fields(PaperGains)})
        params = SlungLoadParams(**{f.name: getattr(args, f.name) for f in fields(SlungLoadParams)})
        nominal = None
        if args.nominal_load_mass is not None:
            if not (math.isfinite(args.nominal_load_mass) and args.nominal_load_mass > 0.0):
                return argument_error(parser, f"argument --nominal-load-mass: must be a finite number > 0, "
                                              f"got {args.nominal_load_mass!r}")
            nominal = SlungLoadParams(params.quad_mass, args.nominal_load_mass, params.cable_length, params.gravity)
        check_attitude_gain(args.attitude_gain)
        if not (math.isfinite(args.dt) and args.dt >= 0.0):
            return argument_error(parser, f"argument --dt: must be a finite number ≥ 0, got {args.dt!r}")
        if args.substeps < 1:
            return argument_error(parser, f"argument --substeps: must be a positive integer, got {args.substeps!r}")
        report = analyze(params, gains, args.attitude_gain, nominal=nominal,
                         dt=args.dt if args.dt > 0.0 else None, substeps=args.substeps)
    except ValueError as exc:
        return argument_error(parser, _as_flag_error(exc))
    _print_report(report)
    out = make_output_dir(args.out)
    status = 0
    if not args.no_plots:
        k_theta_values = tuple(dict.fromkeys((0.0, gains.k_theta, -5.0, 2.0)))
        try:
            report["figures"] = [
                str(plot_root_locus_k_theta(params, gains, out_dir=out)),
                str(plot_root_locus_attitude_gain(params, gains, out_dir=out, k_theta_values=k_theta_values,
                                                  dt=args.dt if args.dt > 0.0 else None, substeps=args.substeps)),
            ]
        except ImportError:
            print(f"{prog}: the plots need matplotlib (pip install -e '.[plot]'), or pass --no-plots",
                  file=sys.stderr)
            status = 2
    with open(out / "analysis.json", "w", encoding="utf-8") as fh:
        json.dump(report, fh, indent=2)
    print(f"\nwrote {out / 'analysis.json'}" + (" and " + ", ".join(report["figures"]) if "figures" in report else ""))
    return status


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
