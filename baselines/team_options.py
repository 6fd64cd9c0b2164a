"""The options ``slungload demo --team N`` and ``slungload analyze --team N`` share: the team
(its size, masses, lengths, load mass, formation) and the controller's nominal load mass."""

from __future__ import annotations

import argparse
import math
from typing import Any

from slungload_gym.cli import positive_float, positive_int

__all__ = ["add_team_arguments", "team_options", "float_list"]


def float_list(text: str) -> tuple[float, ...]:
    """``1.2,1.5,1.0`` -> (1.2, 1.5, 1.0): finite positive numbers, comma-separated."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers, got {text!r}") from None
    if not values or not all(math.isfinite(v) and v > 0.0 for v in values):
        raise argparse.ArgumentTypeError(f"must be finite numbers > 0, got {text!r}")
    return values


def add_team_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--team", type=positive_int, required=True, metavar="N", help="number of quadrotors n")
    parser.add_argument("--quad-masses", type=float_list, default=None,
                        help="M_i [kg], one or n comma-separated (default: the paper's 1.442 each)")
    parser.add_argument("--cable-lengths", type=float_list, default=None,
                        help="L_i [m], one or n comma-separated (default: the paper's 0.9 each)")
    parser.add_argument("--load-mass", type=positive_float, default=None,
                        help="the true load mass m [kg] (default: the team env's, the paper's 0.145)")
    parser.add_argument("--nominal-load-mass", type=float, default=None,
                        help="the load mass m̂ the controller assumes [kg] (default: the true one; 0 = unknown)")
    parser.add_argument("--attitude-gain", type=positive_float, default=None,
                        help="turn on the attitude loop (21) of every quadrotor with this gain k̄ [1/s] (default: off)")
    parser.add_argument("--formation-angle", type=float, default=None,
                        help="the formation's cable angle from the vertical [deg] (default: the env's 30°, 0 for n = 1)")


def team_options(args: argparse.Namespace) -> dict[str, Any]:
    """The team env's keyword options of the parsed flags (per-quadrotor tuples of length n)."""
    options: dict[str, Any] = {"num_quads": args.team}
    for flag, key in (("quad_masses", "quad_masses"), ("cable_lengths", "cable_lengths")):
        values = getattr(args, flag)
        if values is not None:
            options[key] = values * args.team if len(values) == 1 else values
    if args.load_mass is not None:
        options["load_mass"] = args.load_mass
    if args.attitude_gain is not None:
        options["attitude_gain"] = args.attitude_gain
    if args.formation_angle is not None:
        options["formation_angle"] = math.radians(args.formation_angle)
    return options
