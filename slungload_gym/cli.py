"""The ``slungload`` command: the package's front door.

Each subcommand lives in the module that owns it and is imported only when it runs, so that the
core env never pulls in matplotlib, torch or Stable-Baselines3. This is the one place where
``slungload_gym`` reaches up into ``baselines/`` and ``train/``.

It also holds what every subcommand's parser shares: the help formatter that shows each default
(:class:`HelpFormatter`), the ``type=`` validators (:func:`positive_int`, :func:`non_negative_int`,
:func:`positive_float`, :func:`existing_file`, :func:`registered_env_id`, :func:`slungload_env_id`)
and :func:`argument_error`, so that a bad argument ends in argparse's ``prog: error: ...`` and exit
code 2, never a traceback. A missing optional dependency, whether found when the subcommand's module
is imported or later when it runs, ends in one line naming the extra to install, and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Callable

__all__ = ["main", "build_parser", "HelpFormatter", "positive_int", "non_negative_int", "positive_float",
           "non_negative_float", "existing_file", "yaml_file", "output_dir", "output_file", "make_output_dir",
           "OutputError", "registered_env_id", "slungload_env_id", "argument_error", "missing_dependency_message",
           "SUBCOMMANDS", "TEAM_SUBCOMMANDS", "OPTIONAL_DEPENDENCIES"]

# name -> (module, one-line help)
SUBCOMMANDS = {
    "demo": ("slungload_baselines.demo", "fly the paper's controller on the default task, print metrics, write a plot "
                                         "(--team N: the reference team controller, n quadrotors)"),
    "analyze": ("slungload_baselines.analysis_report", "eigenvalues, Routh tables, critical attitude gain, root-locus figures "
                                                       "(--team N: the team's hover equilibrium and eigenvalues)"),
    "reproduce": ("slungload_baselines.reproduce", "reproduce a Section VII study (fig5, fig6, fig7, circle, unknown-mass, all)"),
    "evaluate": ("slungload_baselines.evaluate", "evaluate a policy (reference, lqr, mpc or an SB3 .zip) on the benchmark suite"),
    "bench": ("slungload_benchmarks.bench", "measure steps/s against Gymnasium peers, write JSON and a markdown table"),
    "train": ("slungload_train.train", "train an SB3 agent (ppo|sac|td3, optionally residual) on a suite scenario"),
    "sweep": ("slungload_train.sweep", "tune hyperparameters with Optuna (TPE, median pruning; SQLite or shared PostgreSQL study)"),
}

# `slungload demo --team N` and `slungload analyze --team N` (issue 22) run the team's own modules
TEAM_SUBCOMMANDS = {"demo": "slungload_baselines.team_demo", "analyze": "slungload_baselines.team_analysis"}

# optional import name -> the pyproject extra that installs it
OPTIONAL_DEPENDENCIES = {
    "matplotlib": "plot",
    "torch": "rl",
    "stable_baselines3": "rl",
    "yaml": "rl",
    "tensorboard": "rl",
    "tqdm": "rl",
    "rich": "rl",
}
# per-command advice appended to the missing-dependency line, by extra
_ALTERNATIVES = {("bench", "rl"): " (or pass --no-sb3)", ("analyze", "plot"): " (or pass --no-plots)"}


# --- shared by the subcommands' parsers --------------------------------------------------------------

class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``ArgumentDefaultsHelpFormatter`` that leaves alone a help text which already states its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        help_text = action.help or ""
        if "(default" in help_text:
            return help_text
        return super()._get_help_string(action)


def positive_int(text: str) -> int:
    """argparse ``type=``: an integer ≥ 1."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """argparse ``type=``: an integer ≥ 0."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return value


def _finite_float(text: str, allowed: Callable[[float], bool], requirement: str) -> float:
    """A finite number for which ``allowed(value)`` holds, else the argparse error naming `requirement`."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(value) and allowed(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number {requirement}, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse ``type=``: a finite number > 0."""
    return _finite_float(text, lambda value: value > 0.0, "> 0")


def non_negative_float(text: str) -> float:
    """argparse ``type=``: a finite number ≥ 0."""
    return _finite_float(text, lambda value: value >= 0.0, "≥ 0")


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def existing_file(*suffixes: str, what: str = "file") -> Callable[[str], str]:
    """argparse ``type=``: the path of an existing file whose name ends in one of ``suffixes``."""
    shown = "/".join(suffixes)

    def check(text: str) -> str:
        path = Path(text)
        if suffixes and path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {shown} {what}")
        if not path.is_file():
            raise argparse.ArgumentTypeError(f"{what} {text!r} does not exist")
        return text

    check.__name__ = f"{what.replace(' ', '_')}_path"
    return check


def yaml_file(*suffixes: str, what: str = "yml file") -> Callable[[str], str]:
    """argparse ``type=``: :func:`existing_file` whose text parses as YAML into a mapping (or nothing):
    a corrupt file is refused while parsing the arguments, with the parser's line and column."""
    exists = existing_file(*suffixes, what=what)

    def check(text: str) -> str:
        import yaml  # the rl/sweep extras' PyYAML; missing, it is the one-line missing-dependency message

        exists(text)
        try:
            table = yaml.safe_load(Path(text).read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as error:
            mark = getattr(error, "problem_mark", None)
            where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
            problem = getattr(error, "problem", None) or type(error).__name__
            raise argparse.ArgumentTypeError(f"{what} {text!r} is not valid YAML: {problem}{where}") from None
        except OSError as error:
            raise argparse.ArgumentTypeError(f"cannot read {what} {text!r}: {error.strerror or error}") from None
        if table is not None and not isinstance(table, dict):
            raise argparse.ArgumentTypeError(f"{what} {text!r} must hold a mapping of entries, "
                                             f"not a {type(table).__name__}")
        return text

    check.__name__ = f"{what.replace(' ', '_')}_path"
    return check


def _nearest_existing(path: Path) -> Path:
    path = Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def output_dir(text: str) -> str:
    """argparse ``type=``: a folder to write into, existing or creatable: not a file, not below a file,
    its nearest existing folder writable. (:func:`make_output_dir` creates it when the work starts.)"""
    if not text:
        raise argparse.ArgumentTypeError("must name a folder, got ''")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise argparse.ArgumentTypeError(f"cannot create {text!r}: {str(base)!r} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write {text!r}: {str(base)!r} is not writable")
    return text


def output_file(text: str) -> str:
    """argparse ``type=``: a file to write, existing or creatable: not a folder, its folder as :func:`output_dir`."""
    if not text:
        raise argparse.ArgumentTypeError("must name a file, got ''")
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"cannot write {text!r}: not writable")
    output_dir(str(path.parent) if str(path.parent) else ".")
    return text


class OutputError(ValueError):
    """An output folder that cannot be created or written; its message starts ``argument --FLAG:``."""


def make_output_dir(path: str | os.PathLike, flag: str = "--out") -> Path:
    """Create the output folder ``path`` (and its parents) and check that a file can be written in it;
    raises :class:`OutputError` (``argument --out: cannot write ...``) instead of an ``OSError`` (a
    read-only file system, a path below a file, no space)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        raise OutputError(f"argument {flag}: cannot write to {str(path)!r}: {error.strerror or error}") from None
    return path


def registered_env_id(text: str) -> str:
    """argparse ``type=``: an env id in Gymnasium's registry (the ``slungload_gym/*`` ids included)."""
    _env_spec(text)
    return text


def slungload_env_id(text: str) -> str:
    """argparse ``type=``: a registered env id whose entry point is :class:`slungload_gym.SlungLoadEnv`."""
    from gymnasium.envs.registration import load_env_creator

    from .env import SlungLoadEnv

    spec = _env_spec(text)
    try:
        creator = load_env_creator(spec.entry_point) if isinstance(spec.entry_point, str) else spec.entry_point
    except (ImportError, AttributeError, ValueError) as error:
        raise argparse.ArgumentTypeError(f"cannot load {text!r}'s entry point: {error}") from None
    if not (isinstance(creator, type) and issubclass(creator, SlungLoadEnv)):
        raise argparse.ArgumentTypeError(f"{text!r} is not a slungload_gym env; choose from {_our_ids()}")
    return text


def _env_spec(text: str):
    import gymnasium as gym

    from . import ENV_IDS  # noqa: F401  (importing the package registers the ids)

    try:
        return gym.spec(text)
    except (gym.error.Error, ImportError, ValueError) as error:
        raise argparse.ArgumentTypeError(f"{error} (slungload ids: {_our_ids()})") from None


def _our_ids() -> str:
    from . import ENV_IDS

    return ", ".join(ENV_IDS)


def argument_error(parser: argparse.ArgumentParser, message: str) -> int:
    """What ``parser.error(message)`` prints (usage, then ``prog: error: message``), returning 2
    instead of exiting: for checks that can only run after parsing."""
    parser.print_usage(sys.stderr)
    print(f"{parser.prog}: error: {message}", file=sys.stderr)
    return 2


def missing_dependency_message(command: str, error: ModuleNotFoundError) -> str | None:
    """The one line for a missing optional dependency, or None when ``error`` is about another module."""
    missing = (error.name or "").split(".")[0]
    extra = OPTIONAL_DEPENDENCIES.get(missing)
    if extra is None:
        return None
    return (f"slungload {command}: needs {missing} (optional). Install: pip install -c constraints.txt "
            f"-e '.[{extra}]'" + _ALTERNATIVES.get((command, extra), ""))


# --- the front door ----------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slungload",
        description="slungload_gym: a quadrotor lifting a cable-suspended load (Pereira & Dimarogonas).",
        epilog="Run 'slungload <command> --help' for a command's own options.",
    )
    from . import __version__  # the one version: slungload_gym.__version__, which pyproject.toml reads

    parser.add_argument("--version", action="version", version=f"slungload {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name, (_, help_text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``slungload <command> ...``; returns the exit code (argparse's 2 for a bad argument)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    with warnings.catch_warnings():
        # The commands run the v1 ids on purpose (the shipped checkpoints' stream): Gymnasium's
        # "is out of date, consider v2" notice is for users' own gym.make calls, not for them.
        warnings.filterwarnings("ignore", message=r".*slungload_gym/\w+-v1 is out of date",
                                category=DeprecationWarning)
        return _main(argv)


def _main(argv: list[str]) -> int:
    try:
        return _dispatch(argv)
    except SystemExit as stop:  # argparse's --help (0) and errors (2): a code like every other outcome
        if stop.code is None or isinstance(stop.code, int):
            return int(stop.code or 0)
        print(stop.code, file=sys.stderr)
        return 1


def _dispatch(argv: list[str]) -> int:
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    if argv[0] == "--version":
        parser.parse_args(argv[:1])  # argparse's version action: prints it, exits 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        parser.error(f"unknown command {name!r}; choose from {', '.join(SUBCOMMANDS)}")
    try:  # the subcommands import their optional dependencies lazily: at import time or at run time
        team = name in TEAM_SUBCOMMANDS and any(a == "--team" or a.startswith("--team=") for a in rest)
        module = importlib.import_module(TEAM_SUBCOMMANDS[name] if team else SUBCOMMANDS[name][0])
        result = module.main(rest, prog=f"slungload {name}") if _takes_prog(module.main) else module.main(rest)
    except ModuleNotFoundError as error:
        message = missing_dependency_message(name, error)
        if message is None:
            raise
        print(message, file=sys.stderr)
        return 2
    except OutputError as error:  # an --out folder found unwritable when the command started writing
        print(f"slungload {name}: error: {error}", file=sys.stderr)
        return 2
    return int(result or 0)


def _takes_prog(func) -> bool:
    import inspect

    return "prog" in inspect.signature(func).parameters


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
