"""Sphinx extension: the pages that are generated from the code, so that page and code cannot disagree.

* ``environments/<name>.md``: one page per id in ``gymnasium.registry`` under ``slungload_gym/``
  (and one for the hybrid cable), from :class:`slungload_gym.SlungLoadEnv`'s docstring, which is
  the environment's specification, and from the env itself (its spaces as ``gym.make`` builds
  them, the registered arguments, a frame it renders).
* ``api/<module>.md``: one page per public module (no leading underscore) that has ``__all__``,
  with every name of its ``__all__``.

The pages are written when the build starts (``builder-inited``) into folders the repository
ignores. ``tests/test_docs.py`` builds the site and checks the pages against the env and against
``__all__``. The same functions (:func:`env_page`, :func:`public_modules`) serve the tests.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import textwrap
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]
ENV_DIR = DOCS / "environments" / "generated"
API_DIR = DOCS / "api" / "generated"
PACKAGES = ("slungload_gym", "slungload_baselines", "slungload_train")
ENV_PREFIX = "slungload_gym/"
SINGLE_ENTRY_POINT = "slungload_gym.env:SlungLoadEnv"
# The hybrid slack–taut cable is a mode of every id, not an id: its page shows SlungLoad-v1 with it.
HYBRID = ("SlungLoad-v1-hybrid", "slungload_gym/SlungLoad-v1", {"cable_model": "hybrid"})


# ------------------------------------------------------------------------------------------------
# Environments
def env_ids() -> list[str]:
    """Every registered id of this package's single env (``gymnasium.registry``), in registration order."""
    import gymnasium as gym

    import slungload_gym  # noqa: F401  (registers the ids)

    # The team lift (slungload_gym.team) has its own, handwritten page: environments/team.md.
    return [env_id for env_id in gym.registry if env_id.startswith(ENV_PREFIX)
            and gym.spec(env_id).entry_point == SINGLE_ENTRY_POINT]


def page_name(env_id: str) -> str:
    return env_id.removeprefix(ENV_PREFIX)


def docstring_sections(cls) -> dict[str, str]:
    """The ``## Heading`` sections of a markdown docstring, in order: heading -> body."""
    doc = inspect.cleandoc(cls.__doc__)
    parts = re.split(r"^## (.+)$", doc, flags=re.M)
    sections = {"Summary": parts[0].strip()}
    for heading, body in zip(parts[1::2], parts[2::2]):
        sections[heading.strip()] = body.strip()
    return sections


def docstring_arguments(cls) -> list[str]:
    """The argument names the docstring's ``## Arguments`` section defines: each ````name```` that
    opens a bullet or is followed by its type or default in parentheses (````name```` (...))."""
    body = docstring_sections(cls)["Arguments"]
    names: list[str] = []
    for item in re.split(r"^\* ", body, flags=re.M)[1:]:
        opening = re.match(r"``([A-Za-z_][A-Za-z0-9_]*)``", item)
        found = ([opening.group(1)] if opening else []) + re.findall(r"``([A-Za-z_][A-Za-z0-9_]*)`` \(", item)
        for name in found:
            if name not in names:
                names.append(name)
    return names


def docstring_mentions(cls) -> set[str]:
    """Every ````name```` in the docstring's ``## Arguments`` section."""
    return set(re.findall(r"``([A-Za-z_][A-Za-z0-9_]*)``", docstring_sections(cls)["Arguments"]))


def constructor_arguments(cls) -> list[str]:
    """The env's keyword arguments, from its signature (built from ``EnvConfig``, every option once)."""
    return [name for name, p in inspect.signature(cls).parameters.items() if p.kind is not p.VAR_KEYWORD]


def _md(text: str) -> str:
    """A docstring's Sphinx roles (``:mod:`x```) as MyST roles ({py:mod}`x`)."""
    return re.sub(r":(mod|func|class|data|meth|attr):`([^`]+)`", r"{py:\1}`\2`", text)


def space_row(space) -> str:
    """A space's repr on one line (numpy wraps long bounds) as inline code."""
    return "`" + " ".join(repr(space).split()) + "`"


def _frame(env_id: str, kwargs: dict, png: Path) -> bool:
    """The env's first rendered frame (rgb_array, seed 0), saved as a PNG; False without pygame."""
    import gymnasium as gym

    try:
        env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    except Exception:  # pragma: no cover - pygame missing: the page says so
        return False
    try:
        env.reset(seed=0)
        frame = env.render()
    except ModuleNotFoundError:  # pragma: no cover
        return False
    finally:
        env.close()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    png.parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(png, frame)
    return True


def env_page(env_id: str, kwargs: dict | None = None, name: str | None = None, frame: Path | None = None) -> str:
    """The markdown page of one id: a summary table from the env ``gym.make`` builds, then the class
    docstring's sections (the specification) and the registered task's own docstring."""
    import gymnasium as gym

    from slungload_gym import SlungLoadEnv
    from slungload_gym.tasks import make_task

    kwargs = dict(kwargs or {})
    name = name or page_name(env_id)
    spec = gym.spec(env_id)
    env = gym.make(env_id, **kwargs)
    try:
        action_space, observation_space = env.action_space, env.observation_space
        lag_space = gym.make(env_id, attitude_gain=2.5, **kwargs).observation_space
    finally:
        env.close()
    task_name = spec.kwargs.get("task", "hover")
    task = make_task(task_name)
    sections = docstring_sections(SlungLoadEnv)
    title = f"{page_name(env_id)}" + (" with the hybrid cable" if kwargs else "")
    made = f'gym.make("{env_id}"' + "".join(f", {k}={v!r}" for k, v in kwargs.items()) + ")"
    lines = [
        f"({name})=",
        f"# {title}",
        "",
        "<!-- Generated by docs/_ext/slungload_docs.py from the env and SlungLoadEnv's docstring; do not edit. -->",
        "",
        _md(sections["Summary"]),
        "",
        "| | |",
        "|---|---|",
        f"| Id | `{env_id}` |",
        f"| Make | `{made}` |",
        f"| Task | `{task_name}` ({type(task).__name__}) |",
        f"| Action Space | {space_row(action_space)} |",
        f"| Observation Space | {space_row(observation_space)} |",
        f"| Observation Space, with `attitude_gain` | {space_row(lag_space)} |",
        f"| Episode length | `max_episode_steps={spec.max_episode_steps}` "
        f"({spec.max_episode_steps * 0.02:g} s at the default 0.02 s control period) |",
        f"| Registered keyword arguments | `{spec.kwargs!r}` |",
        f"| Class | {{py:class}}`slungload_gym.env.SlungLoadEnv` |",
        "",
    ]
    if frame is not None:
        lines += [f"![The first frame of {env_id} after reset(seed=0)](../_img/{frame.name})", "",
                  f"*The first frame `{made}` renders after `reset(seed=0)` (`render_mode=\"rgb_array\"`;"
                  " left: side view x–z, right: top view x–y).*", ""]
    lines += ["## Task", "", _md(inspect.cleandoc(type(task).__doc__ or "")), ""]
    if kwargs.get("cable_model") == "hybrid":
        lines += ["## Hybrid cable", "", _md(sections["Hybrid cable"]), ""]
    for heading, body in sections.items():
        if heading in ("Summary", "Hybrid cable"):
            continue
        lines += [f"## {heading}", "", _md(body), ""]
    return "\n".join(lines)


def write_env_pages(out: Path = ENV_DIR, frames: bool = True) -> list[str]:
    """Write one page per id (and the hybrid page); returns the page names, in order."""
    out.mkdir(parents=True, exist_ok=True)
    images = out.parent / "_img"
    entries = [(page_name(i), i, {}) for i in env_ids()] + [HYBRID]
    names = []
    for name, env_id, kwargs in entries:
        png = images / f"{name}.png"
        has_frame = frames and _frame(env_id, kwargs, png)
        text = env_page(env_id, kwargs, name, png if has_frame else None)
        _write_if_changed(out / f"{name}.md", text)
        names.append(name)
    return names


# ------------------------------------------------------------------------------------------------
# API reference
def public_modules() -> list[str]:
    """Every module of the packages without a leading underscore in its path that defines ``__all__``."""
    found = []
    for package in PACKAGES:
        pkg = importlib.import_module(package)
        candidates = [package] + [m.name for m in pkgutil.walk_packages(pkg.__path__, package + ".")]
        for name in candidates:
            if any(part.startswith("_") for part in name.split(".")):
                continue
            module = importlib.import_module(name)
            if hasattr(module, "__all__"):
                found.append(name)
    return found


def defining_module(module, name: str) -> str:
    """Where ``module.name`` is documented: its own module for classes and functions defined
    elsewhere (re-exports), else ``module``."""
    obj = getattr(module, name)
    home = getattr(obj, "__module__", None)
    if (inspect.isclass(obj) or inspect.isfunction(obj)) and home and home != module.__name__:
        return home
    return module.__name__


def api_page(module_name: str) -> str:
    module = importlib.import_module(module_name)
    own, reexported = [], []
    for name in module.__all__:
        home = defining_module(module, name)
        (own if home == module_name else reexported).append((name, home))
    lines = [f"# `{module_name}`", "", "<!-- Generated by docs/_ext/slungload_docs.py from __all__; do not edit. -->", "",
             "```{eval-rst}", f".. automodule:: {module_name}", "   :no-members:", ""]
    if own:
        lines += [".. autosummary::", "   :nosignatures:", ""] + [f"   {name}" for name, _ in own] + [""]
    if reexported:
        lines += ["Re-exported here (documented where they are defined):", "",
                  ".. list-table::", "   :header-rows: 1", "", "   * - name", "     - defined in"]
        for name, home in reexported:
            lines += [f"   * - ``{module_name}.{name}``", f"     - :py:obj:`{home}.{name}`"]
        lines += [""]
    for name, _ in own:
        obj = getattr(module, name)
        if inspect.isclass(obj):
            lines += [f".. autoclass:: {module_name}.{name}", "   :members:", "   :show-inheritance:", ""]
        elif callable(obj):
            lines += [f".. autofunction:: {module_name}.{name}", ""]
        else:
            lines += [f".. autodata:: {module_name}.{name}", "   :no-value:", ""]
    lines += ["```", ""]
    return "\n".join(lines)


def write_api_pages(out: Path = API_DIR) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    modules = public_modules()
    for name in modules:
        _write_if_changed(out / f"{name}.md", api_page(name))
    return modules


def _write_if_changed(path: Path, text: str) -> None:
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


# ------------------------------------------------------------------------------------------------
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`([^`]+)`")


def _rst_problems(text: str, env=None) -> bool:
    """Whether docutils reports a warning or an error on a docstring (Sphinx's roles stubbed)."""
    import io

    import docutils.core
    import docutils.nodes

    stubbed = _ROLE.sub(lambda m: "``" + m.group(1).replace("`", "") + "``", text)
    stream = io.StringIO()
    tree = docutils.core.publish_doctree(stubbed, settings_overrides={
        "report_level": 2, "halt_level": 5, "warning_stream": stream, "file_insertion_enabled": False,
        "raw_enabled": False, "env": env})
    return bool(stream.getvalue().strip()) or any(int(m["level"]) >= 2 for m in tree.findall(docutils.nodes.system_message))


def _escape(line: str) -> str:
    return re.sub(r"([*|`_\\])", r"\\\1", line)


def _docstring(app, what, name, obj, options, lines) -> None:
    """Docstrings as the API reference shows them.

    * A constant without a docstring of its own would show its type's (``dict``'s, ``tuple``'s):
      it shows none.
    * The code's docstrings are written for ``help()``: many use markdown (the env's
      specification, with ``## Heading`` sections) or plain text that is not valid
      reStructuredText (``|P − p|``, bullets without blank lines). Such a docstring is shown
      verbatim, as a literal block under its escaped first line, instead of being misparsed.
    """
    if what in ("data", "attribute") and lines and not isinstance(obj, type):
        own = inspect.getdoc(type(obj)) or ""
        if "\n".join(lines).strip() == own.strip():
            lines[:] = []
            return
    text = "\n".join(lines)
    if not text.strip():
        return
    markdown = any(line.startswith("## ") for line in lines)
    if not markdown and not _rst_problems(text, app.env):
        return
    first = _escape(lines[0].strip())
    body = ["", "::", ""] + ["   " + line if line.strip() else "" for line in lines] + [""]
    if markdown:
        body = ["", "Rendered section by section on every environment page: :doc:`/environments/index`."] + body
    lines[:] = [first] + body


def _builder_inited(app) -> None:
    write_env_pages()
    write_api_pages()


def setup(app):
    app.connect("builder-inited", _builder_inited)
    app.connect("autodoc-process-docstring", _docstring)
    return {"version": "1", "parallel_read_safe": True}
