"""``slungload analyze --team N``: the team's hover equilibrium (the paper's ref [20]) and the
eigenvalues of the reference team controller's closed loop there, from the package's own team
model (:mod:`slungload_gym.team.model`) linearized numerically: its vector field, and one
control period of its step (RK4 + projection, forces held, ξ by forward Euler) as ``log(μ)/dt``.
Prints them and writes ``team_analysis.json`` under ``--out``."""

from __future__ import annotations

import argparse
import json
from typing import Any, Sequence

import numpy as np

from slungload_gym.cli import HelpFormatter, argument_error, make_output_dir, output_dir, positive_int
from slungload_gym.dynamics import DEFAULT_SUBSTEPS
from slungload_gym.team.analysis import (closed_loop_jacobian, continuous_eigenvalues, hover_equilibrium,
                                         package_closed_loop)
from slungload_gym.team.config import TeamConfig
from slungload_gym.team.control import TeamController

from .team_options import add_team_arguments, team_options

__all__ = ["analyze_team", "main"]


def analyze_team(config: TeamConfig, nominal_load_mass: float | None = None, dt: float | None = 0.02,
                 substeps: int = DEFAULT_SUBSTEPS) -> dict[str, Any]:
    """Everything ``slungload analyze --team N`` prints, as a JSON-ready dict (with the config's
    ``attitude_gain``, a number, the closed loop includes the attitude loop (21) per quadrotor)."""
    true_mass = config.load_mass_spec if isinstance(config.load_mass_spec, float) else config.nominal_load_mass
    controller = TeamController.from_env(config, load_mass=true_mass if nominal_load_mass is None else nominal_load_mass)
    eq = hover_equilibrium(config.quad_masses, config.cable_lengths, true_mass, config.gravity, config.formation)
    n = config.num_quads
    report: dict[str, Any] = {
        "num_quads": n, "load_mass": true_mass, "nominal_load_mass": controller.load_mass, "gravity": config.gravity,
        "integral_authority_used": controller.integral_authority(true_mass),
        "quads": [{"mass": float(config.quad_masses[i]), "cable_length": float(config.cable_lengths[i]),
                   "direction": eq.directions[i].tolist(), "tension": float(eq.tensions[i]),
                   "force": eq.forces[i].tolist()} for i in range(n)],
    }
    gain = config.attitude_gain_spec
    if gain is not None and not isinstance(gain, float):
        raise ValueError(f"attitude_gain must be one number for the analysis, got {gain!r}")
    gains = None if gain is None else (gain,) * n
    report["attitude_gain"] = gain
    field, z_star = package_closed_loop(controller, true_mass, attitude_gains=gains)
    report["equilibrium_integral"] = float(z_star[-1])
    report["eigenvalues"] = _complex_list(continuous_eigenvalues(closed_loop_jacobian(field, z_star, n)))
    if dt is not None:
        period, _ = package_closed_loop(controller, true_mass, dt=dt, substeps=substeps, attitude_gains=gains)
        jacobian = closed_loop_jacobian(period, z_star, n)
        report.update(dt=dt, substeps=substeps, spectral_radius=float(np.abs(np.linalg.eigvals(jacobian)).max()),
                      sampled_eigenvalues=_complex_list(continuous_eigenvalues(jacobian, dt)))
    return report


def _complex_list(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _print_report(report: dict[str, Any]) -> None:
    loop = "off" if report["attitude_gain"] is None else f"k̄ = {report['attitude_gain']:g} 1/s"
    print(f"slungload analyze --team {report['num_quads']} — m = {report['load_mass']:g} kg "
          f"(controller m̂ = {report['nominal_load_mass']:g} kg), g = {report['gravity']:g} m/s², attitude loop (21) {loop}")
    print("hover equilibrium (ref [20]): Σ T_i n_i = m g e3, u_i = T_i n_i + M_i g e3")
    for i, quad in enumerate(report["quads"], 1):
        n_i, u_i = np.round(quad["direction"], 4), np.round(quad["force"], 4)
        print(f"  quad {i}: M = {quad['mass']:g} kg, L = {quad['cable_length']:g} m, n^d = {n_i.tolist()}, "
              f"T = {quad['tension']:.4f} N, u = {u_i.tolist()} N")
    print(f"  integral at equilibrium ξ* = {report['equilibrium_integral']:.6g} m·s "
          f"({100 * report['integral_authority_used']:.1f} % of its authority)")
    for key, title in (("eigenvalues", "closed loop, package vector field"),
                       ("sampled_eigenvalues", "closed loop, one period of the package step, log(μ)/dt")):
        if key not in report:
            continue
        values = report[key]
        print(f"{title} ({len(values)} states, max Re {max(v[0] for v in values):+.4f}):")
        print("  " + ", ".join(f"{re:+.4f}{im:+.4f}j" for re, im in values))
    if "spectral_radius" in report:
        print(f"  dt = {report['dt']} s, {report['substeps']} RK4 substeps: spectral radius {report['spectral_radius']:.6f}")


def main(argv: Sequence[str] | None = None, prog: str = "slungload analyze") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=HelpFormatter)
    add_team_arguments(parser)
    parser.add_argument("--dt", type=float, default=0.02, help="control period of the sampled check [s]; 0 skips it")
    parser.add_argument("--substeps", type=positive_int, default=DEFAULT_SUBSTEPS, help="RK4 substeps per period (as the env)")
    parser.add_argument("--out", type=output_dir, default="outputs/analysis", help="output directory")
    args = parser.parse_args(argv)
    if not (np.isfinite(args.dt) and args.dt >= 0.0):
        return argument_error(parser, f"argument --dt: must be a finite number ≥ 0, got {args.dt!r}")
    try:
        config = TeamConfig(**team_options(args))
        report = analyze_team(config, args.nominal_load_mass, args.dt if args.dt > 0.0 else None, args.substeps)
    except ValueError as error:
        return argument_error(parser, str(error))
    _print_report(report)
    out = make_output_dir(args.out)
    (out / "team_analysis.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {out / 'team_analysis.json'}")
    return 0
