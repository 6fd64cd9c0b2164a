"""The ``slungload`` command: the package's front door.

Each subcommand lives in the module that owns it and is imported only when it runs, so that the
core env never pulls in matplotlib, torch or Stable-Baselines3. This is the one place where
``slungload_gym`` reaches up into ``baselines/`` and ``train/``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
SUBCOMMANDS = {
    "demo": ("slungload_baselines.demo", "fly the paper's controller on the default task, print metrics, write a plot"),
    "analyze": ("slungload_gym.analysis", "eigenvalues, Routh tables, critical attitude gain, root-locus figures"),
    "reproduce": ("slungload_baselines.reproduce", "reproduce a Section VII study (fig5, fig6, fig7, circle, unknown-mass, all)"),
    "evaluate": ("slungload_baselines.evaluate", "evaluate a policy (reference or an SB3 .zip) on the benchmark suite"),
    "bench": ("slungload_baselines.bench", "measure steps/s against Gymnasium peers, write JSON and a markdown table"),
    "train": ("slungload_train.train", "train an SB3 agent (ppo|sac|td3, optionally residual) on a suite scenario"),
}


OPTIONAL_DEPENDENCIES = {"matplotlib", "torch", "stable_baselines3", "yaml", "tensorboard", "tqdm", "rich"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slungload",
        description="slungload_gym: a quadrotor lifting a cable-suspended load (Pereira & Dimarogonas).",
        epilog="Run 'slungload <command> --help' for a command's own options.",
    )
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name, (_, help_text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        parser.error(f"unknown command {name!r}; choose from {', '.join(SUBCOMMANDS)}")
    module_name = SUBCOMMANDS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").split(".")[0]
        if missing not in OPTIONAL_DEPENDENCIES:
            raise
        print(f"slungload {name}: needs {missing!r}, an optional dependency. Install the extras: "
              f"pip install -c constraints.txt -e '.[rl]'", file=sys.stderr)
        return 2
    result = module.main(rest, prog=f"slungload {name}") if _takes_prog(module.main) else module.main(rest)
    return int(result or 0)


def _takes_prog(func) -> bool:
    import inspect

    return "prog" in inspect.signature(func).parameters


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
